// Run detail: the inflow forecast the controller steered by (expectation and ±σ band) against
// the actual inflow of the run, per inflow point w1..w6.

import { elementColor } from '../colors.js';
import { axisTitle, hoverUnit } from '../traces.js';
import { axis, band, baseLayout, dates, draw, grid, nulls, timeAxis } from './common.js';

/** cat: the run's TraceCatalogue (the `w_mean`, `w_std` and `w_actual` families, one unit). */
export function drawInflows(div, traces, inflows, startMs, cat) {
  const unit = cat.unitText('w_actual');
  const g = grid(inflows.length, 3, {
    titles: inflows,
    xAxis: timeAxis('model time (UTC)'),
    yAxis: axis(axisTitle('inflow', unit), { rangemode: 'tozero' }),
  });
  const data = [];
  let withForecast = false;
  inflows.forEach((w, i) => {
    const ref = g.refs[i];
    const color = elementColor(w, i);
    const mean = traces.series[cat.name('w_mean', w)];
    const std = traces.series[cat.name('w_std', w)];
    const actual = traces.series[cat.name('w_actual', w)];
    const hasMean = mean && mean.values.some((v) => v !== null && v !== 0);
    if (hasMean && std && std.t.length === mean.t.length) {
      const x = dates(mean, startMs);
      const lo = mean.values.map((m, j) => (m === null ? null : Math.max(0, m - (std.values[j] || 0))));
      const hi = mean.values.map((m, j) => (m === null ? null : m + (std.values[j] || 0)));
      data.push(
        band(x, lo, hi, color, 'forecast E ± σ', {
          xaxis: ref.x,
          yaxis: ref.y,
          legendgroup: 'band',
          showlegend: !withForecast,
        }),
      );
    }
    if (hasMean) {
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: dates(mean, startMs),
        y: nulls(mean.values),
        name: 'forecast E',
        line: { color, width: 1.2, dash: 'dash' },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'mean',
        showlegend: !withForecast,
        hovertemplate: `${w} forecast %{y:.3f}${hoverUnit(cat.unitText('w_mean'))}<extra></extra>`,
      });
      withForecast = true;
    }
    if (actual) {
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: dates(actual, startMs),
        y: nulls(actual.values),
        name: 'actual',
        line: { color: '#1f2933', width: 1.2 },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'actual',
        showlegend: i === 0,
        hovertemplate: `${w} actual %{y:.3f}${hoverUnit(unit)}<extra></extra>`,
      });
    }
  });
  const layout = baseLayout({
    ...g.layout,
    height: 460,
    margin: { l: 64, r: 16, t: 30, b: 40 },
    legend: { orientation: 'h', x: 0, y: 1.06, yanchor: 'bottom' },
  });
  return draw(div, data, layout);
}
