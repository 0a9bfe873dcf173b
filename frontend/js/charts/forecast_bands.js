// Forecasts page (and the Now page): a forecast's expectation per inflow point or gauge with
// its uncertainty band, one panel each.

import { elementColor } from '../colors.js';
import { shownUnit, shownValues } from '../units.js';
import { axis, band, baseLayout, draw, grid, timeAxis } from './common.js';

/**
 * data: {x: [ms...], unit: 'm3/s'|'mm/h', series: {name: {mean: [], std: []}}, k: band width in
 * standard deviations (default 1)}. The values are SI, as the API sends them; they are drawn in
 * the display units of the network in view (units.js).
 */
export function drawForecastBands(div, { x, unit, series, k = 1, height }) {
  const names = Object.keys(series);
  const cols = names.length === 4 ? 2 : 3;
  const quantity = unit === 'mm/h' ? 'rain intensity' : 'inflow';
  const apiUnit = unit === 'mm/h' ? 'mm/h' : 'm3/s';
  const label = shownUnit(apiUnit);
  const g = grid(names.length, cols, {
    titles: names,
    xAxis: timeAxis('time (UTC)'),
    yAxis: axis(`${quantity} (${label})`, { rangemode: 'tozero' }),
  });
  const traces = [];
  names.forEach((name, i) => {
    const ref = g.refs[i];
    const mean = shownValues(series[name].mean, apiUnit);
    const std = shownValues(series[name].std, apiUnit);
    const color = elementColor(name, i);
    const lo = mean.map((m, j) => Math.max(0, m - k * (std[j] || 0)));
    const hi = mean.map((m, j) => m + k * (std[j] || 0));
    traces.push(
      band(x, lo, hi, color, `E ± ${k === 1 ? '' : `${k} `}σ band`, {
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'band',
        showlegend: i === 0,
      }),
      {
        type: 'scatter',
        mode: 'lines',
        x,
        y: mean,
        name: 'expectation E',
        line: { color, width: 1.6 },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'mean',
        showlegend: i === 0,
        hovertemplate: `${name} %{y:.4f} ${label}<extra></extra>`,
      },
    );
  });
  const rows = g.rows;
  const layout = baseLayout({
    ...g.layout,
    height: height || 170 + rows * 170,
    margin: { l: 64, r: 16, t: 30, b: 40 },
    legend: { orientation: 'h', x: 0, y: 1.06, yanchor: 'bottom' },
  });
  return draw(div, traces, layout);
}
