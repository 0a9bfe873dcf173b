// Compare: the volumes of the controlled tanks T2, T3, T4, T6 of every scenario overlaid, one
// colour per scenario (the same colour as its table column).

import { MAX_LINE } from '../colors.js';
import { volume } from '../format.js';
import { digitsFor, shown } from '../units.js';
import { axisTitle, hoverUnit } from '../traces.js';
import { axis, baseLayout, draw, grid, hline, nulls } from './common.js';

/**
 * scenarios: [{label, color, traces}] (traces: GET /runs/{id}/traces or null), tanks: the
 * network's tanks to show ({name, max_volume}), cat: the network's TraceCatalogue (names and
 * unit of the `volume` family).
 */
export function drawCompareVolumes(div, scenarios, tanks, cat) {
  const unit = cat.unitText('volume');
  const g = grid(tanks.length, 2, {
    titles: tanks.map((t) => `${t.name} · max ${volume(t.max_volume)} ${unit}`),
    xAxis: axis('time since the event start (h)', { rangemode: 'tozero' }),
    yAxis: (i) => axis(axisTitle('volume', unit), { range: [0, shown(tanks[i].max_volume, 'volume') * 1.12] }),
  });
  const data = [];
  const marks = [];
  tanks.forEach((tank, i) => {
    const ref = g.refs[i];
    scenarios.forEach((sc) => {
      const s = sc.traces && sc.traces.series[cat.name('volume', tank.name)];
      if (!s) return;
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: s.t.map((t) => t / 3600),
        y: nulls(s.values),
        name: sc.label,
        line: { color: sc.color, width: 1.5 },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: sc.label,
        showlegend: i === 0,
        hovertemplate: `${sc.label}: %{y:,.${digitsFor('volume', 0)}f}${hoverUnit(unit)}<extra></extra>`,
      });
    });
    marks.push(hline(shown(tank.max_volume, 'volume'), { xref: ref.x, yref: ref.y, color: MAX_LINE, label: 'max' }));
  });
  const layout = baseLayout({
    ...g.layout,
    height: 540,
    margin: { l: 64, r: 16, t: 30, b: 40 },
    hovermode: 'x',
    shapes: marks.map((m) => m.shape),
    annotations: [...g.layout.annotations, ...marks.map((m) => m.annotation)],
    legend: { orientation: 'h', x: 0, y: 1.05, yanchor: 'bottom' },
  });
  return draw(div, data, layout);
}
