// One observed-plus-planned timeline per tank: the last hours of observations, the plan's
// expectation and its band (E - Q·σ .. the gamma-quantile volume_upper) ahead, the maximum and
// a "now" line. Redrawn in place (Plotly.react) when the page refreshes.

import { alpha, MAX_LINE } from '../colors.js';
import { axis, baseLayout, CONFIG, plotly, timeAxis } from '../charts/common.js';
import { parseTime, UNIT } from '../format.js';
import { shownValues } from '../units.js';

const OBS = '#1f2933';
const PLAN = '#0b5394';

function planTraces(plan, tank) {
  if (!plan || !plan.volumes || !plan.volumes[tank]) return [];
  const t0 = parseTime(plan.time);
  const e = shownValues(plan.volumes[tank], 'm3'); // SI in, the display unit out (units.js)
  const x = e.map((_, k) => new Date(t0 + k * plan.dt * 1000).toISOString());
  const upper = shownValues((plan.volume_upper || {})[tank] || plan.volumes[tank], 'm3');
  const std = shownValues((plan.volume_std || {})[tank] || e.map(() => 0), 'm3');
  const q = plan.quantile || 0;
  const lower = e.map((v, k) => (v === null ? null : Math.max(0, v - q * (std[k] || 0))));
  return [
    { x, y: lower, mode: 'lines', line: { width: 0 }, hoverinfo: 'skip', showlegend: false, name: 'band low' },
    { x, y: upper, mode: 'lines', line: { width: 0 }, fill: 'tonexty', fillcolor: alpha(PLAN, 0.18), name: `band (γ = ${plan.gamma})` },
    { x, y: e, mode: 'lines', line: { color: PLAN, width: 2 }, name: 'planned E' },
  ];
}

/** Draw (or redraw) the timeline of ``tank`` into ``div``. */
export async function drawTimeline(div, { tank, maxVolume: maxSI, points, plan, now }) {
  const Plotly = await plotly();
  const maxVolume = shownValues([maxSI], 'm3')[0];
  const data = [
    { x: points.map((p) => new Date(p[0]).toISOString()), y: shownValues(points.map((p) => p[1]), 'm3'), mode: 'lines+markers', marker: { size: 4 }, line: { color: OBS, width: 1.5 }, name: 'observed' },
    ...planTraces(plan, tank),
  ];
  const nowIso = now ? new Date(parseTime(now)).toISOString() : null;
  const shapes = [
    { type: 'line', xref: 'paper', x0: 0, x1: 1, y0: maxVolume, y1: maxVolume, line: { color: MAX_LINE, dash: 'dash', width: 1.5 } },
  ];
  if (nowIso) shapes.push({ type: 'line', yref: 'paper', y0: 0, y1: 1, x0: nowIso, x1: nowIso, line: { color: '#8a5a00', width: 1.5 } });
  const layout = baseLayout({
    title: { text: tank, font: { size: 13 }, x: 0, xanchor: 'left' },
    height: 220,
    margin: { l: 56, r: 12, t: 28, b: 36 },
    showlegend: false,
    xaxis: timeAxis(''),
    yaxis: axis(UNIT.volume, { rangemode: 'tozero', range: [0, maxVolume * 1.08] }),
    shapes,
    annotations: nowIso ? [{ x: nowIso, y: 1, yref: 'paper', text: 'now', showarrow: false, yanchor: 'bottom', font: { size: 10, color: '#8a5a00' } }] : [],
    uirevision: tank,
  });
  await Plotly.react(div, data, layout, CONFIG);
  div.dataset.drawn = String(Number(div.dataset.drawn || 0) + 1);
}
