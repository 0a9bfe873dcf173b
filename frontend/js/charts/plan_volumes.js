// Now page: the planned tank volumes over the horizon against each tank's maximum, with the
// band the chance constraints were planned for (E ± Q(γ)·σ).

import { elementColor, MAX_LINE } from '../colors.js';
import { num, parseTime } from '../format.js';
import { axis, band, baseLayout, draw, grid, hline, timeAxis } from './common.js';

/**
 * plan: GET /plans/latest. q: the quantile Q(γ) the band is drawn with; bandLabel: its legend.
 */
export function drawPlanVolumes(div, plan, { q, bandLabel }) {
  const t0 = parseTime(plan.time);
  const tanks = plan.tanks;
  const g = grid(tanks.length, 3, {
    titles: tanks.map((t) => `${t} · max ${num(plan.max_volume[t])} m³`),
    xAxis: timeAxis('time (UTC)', { tickformat: '%H:%M' }),
    yAxis: (i) => axis('volume (m³)', { rangemode: 'tozero', range: [0, plan.max_volume[tanks[i]] * 1.12] }),
  });
  const traces = [];
  const shapes = [];
  tanks.forEach((tank, i) => {
    const ref = g.refs[i];
    const mean = plan.volumes[tank] || [];
    const std = plan.volume_std[tank] || [];
    const x = mean.map((_, k) => t0 + k * plan.dt * 1000);
    const color = elementColor(tank);
    const lo = mean.map((v, k) => (v === null ? null : Math.max(0, v - q * (std[k] || 0))));
    const hi = mean.map((v, k) => (v === null ? null : v + q * (std[k] || 0)));
    traces.push(
      band(x, lo, hi, color, bandLabel, {
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'band',
        showlegend: i === 0,
      }),
      {
        type: 'scatter',
        mode: 'lines+markers',
        marker: { size: 3 },
        x,
        y: mean,
        name: 'planned volume E',
        line: { color, width: 2 },
        xaxis: ref.x,
        yaxis: ref.y,
        legendgroup: 'mean',
        showlegend: i === 0,
        hovertemplate: `${tank} %{y:,.0f} m³<extra></extra>`,
      },
    );
    const max = hline(plan.max_volume[tank], { xref: ref.x, yref: ref.y, color: MAX_LINE, label: 'max' });
    shapes.push(max);
  });
  const layout = baseLayout({
    ...g.layout,
    height: 470,
    margin: { l: 64, r: 16, t: 30, b: 40 },
    shapes: shapes.map((s) => s.shape),
    annotations: [...g.layout.annotations, ...shapes.map((s) => s.annotation).filter(Boolean)],
    legend: { orientation: 'h', x: 0, y: 1.1, yanchor: 'bottom' },
  });
  return draw(div, traces, layout);
}
