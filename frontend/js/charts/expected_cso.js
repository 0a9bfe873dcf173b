// Now page: the overflow volume the plan expects per structure over its horizon.

import { elementColor } from '../colors.js';
import { num } from '../format.js';
import { axis, baseLayout, draw } from './common.js';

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
  const top = Math.max(1, ...values) * 1.2;
  const layout = baseLayout({
    height: 280,
    showlegend: false,
    hovermode: 'closest',
    margin: { l: 64, r: 16, t: 16, b: 48 },
    xaxis: axis('structure (tank)', { type: 'category' }),
    yaxis: axis('expected CSO volume (m³)', { range: [0, top], tickformat: ',.0f' }),
  });
  return draw(div, [trace], layout);
}
