// Run detail: the outflow the controller planned for each orifice against the flow SWMM realized.

import { elementColor } from '../colors.js';
import { axisTitle, hoverUnit } from '../traces.js';
import { axis, baseLayout, dates, draw, grid, nulls, timeAxis } from './common.js';

/** cat: the run's TraceCatalogue (the `planned` and `realized` families, one unit). */
export function drawOutflows(div, traces, orifices, startMs, cat) {
  const unit = cat.unitText('realized');
  const g = grid(orifices.length, 2, {
    titles: orifices.map((o) => `${o} outflow`),
    xAxis: timeAxis('model time (UTC)'),
    yAxis: axis(axisTitle('flow', unit), { rangemode: 'tozero' }),
  });
  const data = [];
  orifices.forEach((o, i) => {
    const ref = g.refs[i];
    const color = elementColor(o);
    const planned = traces.series[cat.name('planned', o)];
    const realized = traces.series[cat.name('realized', o)];
    if (planned) {
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: dates(planned, startMs),
        y: nulls(planned.values),
        name: 'planned',
        line: { color: '#52606d', width: 1.2, dash: 'dot', shape: 'hv' },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'planned',
        showlegend: i === 0,
        hovertemplate: `${o} planned %{y:.3f}${hoverUnit(cat.unitText('planned'))}<extra></extra>`,
      });
    }
    if (realized) {
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: dates(realized, startMs),
        y: nulls(realized.values),
        name: 'realized (SWMM)',
        line: { color, width: 1.4 },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'realized',
        showlegend: i === 0,
        hovertemplate: `${o} realized %{y:.3f}${hoverUnit(unit)}<extra></extra>`,
      });
    }
  });
  const layout = baseLayout({
    ...g.layout,
    height: 440,
    margin: { l: 64, r: 16, t: 30, b: 40 },
    legend: { orientation: 'h', x: 0, y: 1.06, yanchor: 'bottom' },
  });
  return draw(div, data, layout);
}
