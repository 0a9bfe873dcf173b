// A tank's timeline as an interactive Plotly chart (zoom, pan, hover), drawn only when the
// operator asks for it (the "Interactive" toggle of now/timeline.js): the first render of the
// Now page draws light SVG and never loads Plotly. Draws the series timeline.js computed (in
// the display units), the maximum dashed, the fill limit dotted and the "now" line, as the SVG
// timeline does.

import { alpha, MAX_LINE, TIMELINE } from '../colors.js';
import { axis, baseLayout, CONFIG, plotly, timeAxis } from '../charts/common.js';
import { UNIT } from '../format.js';

const iso = (ms) => new Date(ms).toISOString();

/** Draw (or redraw in place, Plotly.react) ``series`` (timeline.js timelineSeries) into ``div``. */
export async function drawInteractive(div, series, height) {
  const Plotly = await plotly();
  const { observed, plan, maxVolume, now } = series;
  const data = [
    { x: observed.x.map(iso), y: observed.y, mode: 'lines+markers', marker: { size: 4 }, line: { color: TIMELINE.observed, width: 1.5 }, name: 'observed' },
  ];
  if (plan) {
    const x = plan.x.map(iso);
    data.push(
      { x, y: plan.lower, mode: 'lines', line: { width: 0 }, hoverinfo: 'skip', showlegend: false, name: 'band low' },
      { x, y: plan.upper, mode: 'lines', line: { width: 0 }, fill: 'tonexty', fillcolor: alpha(TIMELINE.planned, 0.18), name: `band (γ = ${plan.gamma})` },
      { x, y: plan.expected, mode: 'lines', line: { color: TIMELINE.planned, width: 2 }, name: 'planned E' },
    );
  }
  const shapes = [
    { type: 'line', xref: 'paper', x0: 0, x1: 1, y0: maxVolume, y1: maxVolume, line: { color: MAX_LINE, dash: 'dash', width: 1.5 } },
  ];
  if (series.limit !== null) shapes.push({ type: 'line', xref: 'paper', x0: 0, x1: 1, y0: series.limit, y1: series.limit, line: { color: TIMELINE.limit, dash: 'dot', width: 1.2 } });
  if (now !== null) shapes.push({ type: 'line', yref: 'paper', y0: 0, y1: 1, x0: iso(now), x1: iso(now), line: { color: TIMELINE.now, width: 1.5 } });
  const layout = baseLayout({
    height,
    margin: { l: 56, r: 12, t: 8, b: 36 },
    showlegend: false,
    xaxis: timeAxis(''),
    yaxis: axis(UNIT.volume, { rangemode: 'tozero', range: [0, series.top] }),
    shapes,
    annotations: now !== null ? [{ x: iso(now), y: 1, yref: 'paper', text: 'now', showarrow: false, yanchor: 'top', xanchor: 'left', font: { size: 10, color: TIMELINE.now } }] : [],
    uirevision: series.tank,
  });
  await Plotly.react(div, data, layout, CONFIG);
}

/** Plotly's chart out of ``div`` (its listeners and memory), when the operator goes back. */
export function dropInteractive(div) {
  if (window.Plotly) window.Plotly.purge(div);
}
