// Now page: the overflow volume the plan expects per structure over its horizon.

import { elementColor } from '../colors.js';
import { num } from '../format.js';
import { allZero, axis, baseLayout, draw, emptyAnnotation, wholeUnitAxis } from './common.js';

export function drawExpectedCso(div, expected) {
  const names = Object.keys(expected);
  const values = names.map((n) => expected[n]);
  const trace = {
    type: 'bar',
    x: names,
    y: values,
    marker: { color: names.map((n) => elementColor(n)) },
    text: values.map((v) => `${num(v)} m³`),
    textposition: 'outside',
    cliponaxis: false,
    hovertemplate: '%{x}: %{y:,.0f} m³<extra></extra>',
    name: 'expected CSO',
  };
  const none = allZero(values, 0.5);
  const layout = baseLayout({
    height: 280,
    showlegend: false,
    hovermode: 'closest',
    margin: { l: 64, r: 16, t: 16, b: 48 },
    xaxis: axis('structure (tank)', { type: 'category' }),
    yaxis: axis('expected CSO volume (m³)', wholeUnitAxis(values)),
    annotations: none ? [emptyAnnotation('No overflow expected over the horizon (every structure below 1 m³)')] : [],
  });
  div.dataset.empty = none ? 'true' : 'false';
  return draw(div, [trace], layout);
}
