// Compare: the CSO volume per structure, one bar per scenario (colours as in the tables).

import { digitsFor, shown, unit } from '../units.js';
import { allZero, axis, baseLayout, draw, emptyAnnotation, wholeUnitAxis } from './common.js';

/** table: the report's CSO table (SI, m3; shown in the display units, units.js); colors: one per column. */
export function drawCompareCso(div, table, colors) {
  const u = unit('volume');
  const rows = table.rows.filter((r) => r.kind === 'volume' && !['River', 'Creek', 'Total'].includes(r.label));
  const data = table.columns.map((col, j) => ({
    type: 'bar',
    name: col,
    x: rows.map((r) => r.label),
    y: rows.map((r) => shown(r.values[j], 'volume')),
    marker: { color: colors[j] },
    hovertemplate: `${col}: %{x} %{y:,.${digitsFor('volume', 0)}f} ${u}<extra></extra>`,
  }));
  const layout = baseLayout({
    height: 320,
    barmode: 'group',
    hovermode: 'closest',
    margin: { l: 64, r: 16, t: 16, b: 48 },
    xaxis: axis('structure', { type: 'category' }),
    yaxis: axis(`CSO volume (${u})`, wholeUnitAxis(data.flatMap((d) => d.y))),
    legend: { orientation: 'h', x: 0, y: 1.02, yanchor: 'bottom' },
  });
  const none = allZero(data.flatMap((d) => d.y), 0.5);
  if (none) layout.annotations = [emptyAnnotation('No CSO at any structure in these runs')];
  div.dataset.empty = none ? 'true' : 'false';
  return draw(div, data, layout);
}
