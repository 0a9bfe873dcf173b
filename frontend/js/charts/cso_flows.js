// Run detail: the overflow rate at each CSO structure (tanks T1..T6, pipes P7..P10).

import { elementColor } from '../colors.js';
import { axisTitle, hoverUnit } from '../traces.js';
import { allZero, axis, baseLayout, dates, draw, emptyAnnotation, grid, nulls, timeAxis } from './common.js';

/**
 * structures: the network's [{label, receiving}]; tanks and pipes get a panel each; cat: the
 * run's TraceCatalogue (names and unit of the `cso` family).
 */
export function drawCsoFlows(div, traces, structures, startMs, cat) {
  const unit = cat.unitText('cso');
  const groups = [
    { title: 'tank overflows', items: structures.filter((s) => /^T/.test(s.label)) },
    { title: 'pipe CSO structures', items: structures.filter((s) => !/^T/.test(s.label)) },
  ].filter((gr) => gr.items.length);
  const g = grid(groups.length, 2, {
    titles: groups.map((gr) => gr.title),
    xAxis: timeAxis('model time (UTC)'),
    yAxis: axis(axisTitle('CSO flow', unit), { rangemode: 'tozero' }),
  });
  const data = [];
  const notes = [];
  groups.forEach((gr, i) => {
    const ref = g.refs[i];
    const values = gr.items.flatMap((s) => (traces.series[cat.name('cso', s.label)] || { values: [] }).values);
    if (allZero(values)) {
      // a panel of zeros: say so, and give it a 0-1 axis instead of Plotly's -1..1 guess
      g.layout[ref.yaxis] = { ...g.layout[ref.yaxis], range: [0, 1], rangemode: undefined };
      notes.push(emptyAnnotation(`no ${gr.title.replace(/s$/, '')} in this window`, { xref: `${ref.x} domain`, yref: `${ref.y} domain` }));
    }
    for (const s of gr.items) {
      const tr = traces.series[cat.name('cso', s.label)];
      if (!tr) continue;
      data.push({
        type: 'scatter',
        mode: 'lines',
        x: dates(tr, startMs),
        y: nulls(tr.values),
        name: `${s.label} (${s.receiving})`,
        line: { color: elementColor(s.label), width: 1.3 },
        xaxis: ref.x,
        yaxis: ref.y,
        hovertemplate: `${s.label} %{y:.3f}${hoverUnit(unit)}<extra></extra>`,
      });
    }
  });
  div.dataset.emptyPanels = String(notes.length);
  const layout = baseLayout({
    ...g.layout,
    annotations: [...g.layout.annotations, ...notes],
    height: 340,
    margin: { l: 64, r: 16, t: 30, b: 40 },
    legend: { orientation: 'h', x: 0, y: 1.08, yanchor: 'bottom' },
  });
  return draw(div, data, layout);
}
