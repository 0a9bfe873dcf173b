// Run detail: the settings the controller gave the orifices V2, V3, V4, V6 (0 = closed, 1 = open).

import { elementColor } from '../colors.js';
import { axisTitle, hoverUnit } from '../traces.js';
import { axis, baseLayout, dates, draw, nulls, timeAxis } from './common.js';

/** cat: the run's TraceCatalogue (names and unit of the `setting` family; 1: 0 closed, 1 open). */
export function drawOrificeSettings(div, traces, orifices, startMs, cat) {
  const unit = cat.unitText('setting', '0–1, fraction open');
  const hover = cat.unit('setting') === '1' ? '' : hoverUnit(unit);
  const data = orifices
    .filter((o) => traces.series[cat.name('setting', o)])
    .map((o) => {
      const s = traces.series[cat.name('setting', o)];
      return {
        type: 'scatter',
        mode: 'lines',
        line: { shape: 'hv', width: 1.4, color: elementColor(o) },
        x: dates(s, startMs),
        y: nulls(s.values),
        name: o,
        hovertemplate: `${o} %{y:.3f}${hover}<extra></extra>`,
      };
    });
  const layout = baseLayout({
    height: 280,
    margin: { l: 64, r: 16, t: 16, b: 40 },
    xaxis: timeAxis('model time (UTC)'),
    yaxis: axis(axisTitle('setting', unit), { range: [-0.03, 1.05] }),
    legend: { orientation: 'h', x: 0, y: 1.02, yanchor: 'bottom' },
  });
  return draw(div, data, layout);
}
