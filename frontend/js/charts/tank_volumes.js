// Run detail: the volume of each tank T1..T6 over the run, with its maximum.

import { elementColor, MAX_LINE } from '../colors.js';
import { volume } from '../format.js';
import { digitsFor, shown } from '../units.js';
import { axisTitle, hoverUnit } from '../traces.js';
import { axis, baseLayout, dates, draw, grid, hline, nulls, timeAxis } from './common.js';

/**
 * traces: GET /runs/{id}/traces (the volumes); tanks: the network's tanks; startMs: x origin;
 * cat: the run's TraceCatalogue (names and unit of the `volume` family).
 */
export function drawTankVolumes(div, traces, tanks, startMs, cat) {
  const unit = cat.unitText('volume');
  const g = grid(tanks.length, 3, {
    titles: tanks.map((t) => `${t.name} · max ${volume(t.max_volume)} ${unit}`),
    xAxis: timeAxis('model time (UTC)'),
    yAxis: (i) => axis(axisTitle('volume', unit), { range: [0, shown(tanks[i].max_volume, 'volume') * 1.12] }),
  });
  const data = [];
  const marks = [];
  tanks.forEach((tank, i) => {
    const ref = g.refs[i];
    const s = traces.series[cat.name('volume', tank.name)];
    if (s) {
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: dates(s, startMs),
        y: nulls(s.values),
        name: `V ${tank.name}`,
        line: { color: elementColor(tank.name), width: 1.5 },
        xaxis: ref.x,
        yaxis: ref.y,
        showlegend: false,
        hovertemplate: `${tank.name} %{y:,.${digitsFor('volume', 0)}f}${hoverUnit(unit)}<extra></extra>`,
      });
    }
    marks.push(hline(shown(tank.max_volume, 'volume'), { xref: ref.x, yref: ref.y, color: MAX_LINE, label: 'max' }));
  });
  const layout = baseLayout({
    ...g.layout,
    height: 460,
    margin: { l: 64, r: 16, t: 28, b: 40 },
    shapes: marks.map((m) => m.shape),
    annotations: [...g.layout.annotations, ...marks.map((m) => m.annotation)],
  });
  return draw(div, data, layout);
}
