// One observed-plus-planned timeline per tank, as light SVG (like the schematic): the last hours
// of observations, the plan's expectation and its band (E - Q·σ .. the gamma-quantile
// volume_upper) ahead, the maximum (dashed), the fill limit (dotted) and a "now" line, value and time ticks with the
// display unit (units.js), and a readout of the values under the pointer (or the arrow keys).
// No Plotly: the page's first render needs none. Each refresh updates the same SVG in place
// (its paths' data, one more marker for a new observation); "Interactive" opens the same series
// in Plotly (timeline_plotly.js, Plotly loaded then) and keeps it there until it is pressed again.

import { alpha, MAX_LINE, TIMELINE } from '../colors.js';
import { h } from '../dom.js';
import { num, parseTime, UNIT } from '../format.js';
import { digitsFor, shownValues } from '../units.js';
import { bandPath, clock, day, extent, linear, linePath, nearest, niceTicks, px, tickLabel, timeTicks } from './svgplot.js';
import { drawInteractive, dropInteractive } from './timeline_plotly.js';

const NS = 'http://www.w3.org/2000/svg';
export const HEIGHT = 196; // the SVG's; the heading's line above it fills the 220 px box
const M = { l: 54, r: 20, t: 12, b: 34 };
const BACK_MS = 3 * 3600 * 1000; // the span shown when there is nothing to show
const TOLERANCE_MS = 150000; // a readout shows a series' sample this near the pointer's (half a step)

function s(tag, attrs = {}, ...children) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== null && v !== undefined) el.setAttribute(k, String(v));
  for (const c of children) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

/** What the timeline of ``tank`` shows, in the display units (units.js), times in ms: the
 *  observed series, the plan's expectation and band (null without a plan for the tank), the
 *  maximum, now, the top of the value axis and the time span (the data's, with now when it is
 *  within 3 h of it; the 3 h up to now without data). */
export function timelineSeries({ tank, maxVolume: maxSI, points, plan, now, limitPct = null }) {
  const observed = { x: points.map((p) => p[0]), y: shownValues(points.map((p) => p[1]), 'm3') };
  let planned = null;
  if (plan && plan.volumes && plan.volumes[tank]) {
    const t0 = parseTime(plan.time);
    const e = shownValues(plan.volumes[tank], 'm3'); // SI in, the display unit out (units.js)
    const upper = shownValues((plan.volume_upper || {})[tank] || plan.volumes[tank], 'm3');
    const std = shownValues((plan.volume_std || {})[tank] || e.map(() => 0), 'm3');
    const q = plan.quantile || 0;
    planned = {
      x: e.map((_, k) => t0 + k * plan.dt * 1000),
      expected: e,
      lower: e.map((v, k) => (v === null ? null : Math.max(0, v - q * (std[k] || 0)))),
      upper,
      gamma: plan.gamma,
    };
  }
  const maxVolume = shownValues([maxSI], 'm3')[0];
  const nowMs = now ? parseTime(now) : null;
  const ys = extent(observed.y, planned && planned.upper, planned && planned.expected);
  const top = Math.max(maxVolume * 1.08, ys ? ys[1] * 1.04 : 0) || 1;
  const at = nowMs ?? Date.now();
  // the data's span, with now when it is near (an old plan does not squash it to a line)
  let span = extent(observed.x, planned && planned.x);
  if (!span) span = [at - BACK_MS, at];
  else if (nowMs !== null && nowMs >= span[0] - BACK_MS && nowMs <= span[1] + BACK_MS) span = [Math.min(span[0], nowMs), Math.max(span[1], nowMs)];
  if (span[0] === span[1]) span[0] -= BACK_MS; // one point alone: it stands at the right
  const limit = Number.isFinite(limitPct) && limitPct > 0 && limitPct < 100 ? (maxVolume * limitPct) / 100 : null;
  return { tank, observed, plan: planned, maxVolume, limit, limitPct: limit === null ? null : limitPct, now: nowMs, top, span };
}

function build(div) {
  const readout = h('div', { class: 'tl-readout', 'aria-live': 'polite' }); // over the plot's top
  const toggle = h('button', { type: 'button', class: 'btn small tl-toggle', 'aria-pressed': 'false', title: 'Open this timeline in Plotly (zoom, pan, hover)' }, 'Interactive');
  const head = h('div', { class: 'tl-head' }, h('span', { class: 'tl-title' }), toggle);
  const svg = s('svg', { class: 'timeline', height: HEIGHT, tabindex: 0, role: 'img' });
  const el = {
    grid: s('g', { class: 'tl-grid' }),
    band: s('path', { class: 'tl-band', fill: alpha(TIMELINE.planned, 0.18), 'data-series': 'band' }),
    expected: s('path', { class: 'tl-expected', fill: 'none', stroke: TIMELINE.planned, 'stroke-width': 2, 'data-series': 'planned E' }),
    observed: s('path', { class: 'tl-observed', fill: 'none', stroke: TIMELINE.observed, 'stroke-width': 1.5, 'data-series': 'observed' }),
    markers: s('g', { class: 'tl-markers', fill: TIMELINE.observed }),
    max: s('line', { class: 'tl-max', stroke: MAX_LINE, 'stroke-width': 1.5, 'stroke-dasharray': '6 4' }),
    maxLabel: s('text', { class: 'tl-max-label', fill: MAX_LINE, 'text-anchor': 'end' }, 'max'),
    limit: s('line', { class: 'tl-limit', stroke: TIMELINE.limit, 'stroke-width': 1.2, 'stroke-dasharray': '2 3' }),
    limitLabel: s('text', { class: 'tl-limit-label', fill: TIMELINE.limit, 'text-anchor': 'end' }),
    now: s('line', { class: 'tl-now', stroke: TIMELINE.now, 'stroke-width': 1.5 }),
    nowLabel: s('text', { class: 'tl-now-label', fill: TIMELINE.now }, 'now'),
    xaxis: s('g', { class: 'tl-xaxis' }),
    yaxis: s('g', { class: 'tl-yaxis' }),
    ytitle: s('text', { class: 'tl-ytitle', 'text-anchor': 'middle' }),
    empty: s('text', { class: 'tl-empty', 'text-anchor': 'middle' }, 'no observations and no plan'),
    guide: s('line', { class: 'tl-guide', stroke: '#52606d', 'stroke-width': 1, 'stroke-dasharray': '2 2' }),
    dots: s('g', { class: 'tl-dots' }),
  };
  const hover = s('g', { class: 'tl-hover', visibility: 'hidden' }, el.guide, el.dots);
  svg.append(el.grid, el.band, el.expected, el.observed, el.markers, el.limit, el.limitLabel, el.max, el.maxLabel, el.now, el.nowLabel, el.xaxis, el.yaxis, el.ytitle, el.empty, hover);
  div.replaceChildren(head, svg, readout);
  const tl = { div, head, svg, readout, toggle, hover, el, series: null, width: 0, sx: null, sy: null, cursor: null, plotly: null };
  svg.addEventListener('pointermove', (ev) => pointAt(tl, ev));
  svg.addEventListener('pointerdown', (ev) => pointAt(tl, ev));
  svg.addEventListener('pointerleave', () => hideReadout(tl));
  svg.addEventListener('blur', () => hideReadout(tl));
  svg.addEventListener('keydown', (ev) => keyAt(tl, ev));
  toggle.addEventListener('click', () => setInteractive(tl, !tl.plotly).catch(() => {}));
  if (typeof ResizeObserver === 'function') {
    new ResizeObserver(() => {
      if (tl.series && !tl.plotly && div.clientWidth && div.clientWidth !== tl.width) render(tl);
    }).observe(div);
  }
  return tl;
}

function ticksY(tl, width, sy) {
  const { step, ticks } = niceTicks(0, tl.series.top, 4);
  const top = ticks.length ? ticks[ticks.length - 1] : 0;
  tl.el.yaxis.replaceChildren(
    s('line', { class: 'tl-axis', x1: M.l, x2: M.l, y1: M.t, y2: HEIGHT - M.b }),
    ...ticks.map((v) => s('text', { x: M.l - 6, y: px(sy(v)), dy: '0.32em', 'text-anchor': 'end', 'data-value': v }, tickLabel(v, step, top))),
  );
  tl.el.grid.replaceChildren(...ticks.filter((v) => v > 0).map((v) => s('line', { x1: M.l, x2: width - M.r, y1: px(sy(v)), y2: px(sy(v)) })));
}

function ticksX(tl, width, sx) {
  const [t0, t1] = tl.series.span;
  const { ticks } = timeTicks(t0, t1, Math.max(2, Math.floor((width - M.l - M.r) / 64)));
  const y = HEIGHT - M.b;
  tl.el.xaxis.replaceChildren(
    s('line', { class: 'tl-axis', x1: M.l, x2: width - M.r, y1: y, y2: y }),
    ...ticks.map((t, i) => {
      const g = s('g', { transform: `translate(${px(sx(t))},${y})`, 'data-time': new Date(t).toISOString() },
        s('line', { y2: 4 }), s('text', { y: 15, 'text-anchor': 'middle' }, clock(t)));
      // the date under the first tick and under each midnight
      if (i === 0 || clock(t) === '00:00') g.append(s('text', { y: 27, 'text-anchor': 'middle', class: 'tl-day' }, day(t)));
      return g;
    }),
  );
}

/** Lay the series out at the box's width (``box``: measured by the caller, else read here):
 *  every attribute of the same elements, no new SVG. */
function render(tl, box = tl.div.clientWidth) {
  const S = tl.series;
  const width = Math.max(240, box || 340);
  tl.width = box;
  tl.svg.setAttribute('width', width);
  tl.svg.setAttribute('viewBox', `0 0 ${width} ${HEIGHT}`);
  const sx = linear(S.span, [M.l, width - M.r]);
  const sy = linear([0, S.top], [HEIGHT - M.b, M.t]);
  tl.sx = sx;
  tl.sy = sy;
  ticksY(tl, width, sy);
  ticksX(tl, width, sx);
  const { el } = tl;
  el.ytitle.setAttribute('transform', `translate(12,${px((M.t + HEIGHT - M.b) / 2)}) rotate(-90)`);
  el.ytitle.textContent = UNIT.volume;
  const P = S.plan;
  el.band.setAttribute('d', P ? bandPath(P.x, P.lower, P.upper, sx, sy) : '');
  el.expected.setAttribute('d', P ? linePath(P.x, P.expected, sx, sy) : '');
  el.observed.setAttribute('d', linePath(S.observed.x, S.observed.y, sx, sy));
  const pts = S.observed.x.map((x, i) => [x, S.observed.y[i]]).filter(([, y]) => y !== null && y !== undefined && Number.isFinite(y));
  while (el.markers.children.length > pts.length) el.markers.lastChild.remove();
  while (el.markers.children.length < pts.length) el.markers.append(s('circle', { r: 2 }));
  pts.forEach(([x, y], i) => {
    const c = el.markers.children[i];
    c.setAttribute('cx', px(sx(x)));
    c.setAttribute('cy', px(sy(y)));
  });
  const yMax = px(sy(S.maxVolume));
  for (const [k, v] of Object.entries({ x1: M.l, x2: width - M.r, y1: yMax, y2: yMax })) el.max.setAttribute(k, v);
  el.maxLabel.setAttribute('x', width - M.r - 2);
  el.maxLabel.setAttribute('y', yMax - 3);
  const hasLimit = S.limit !== null;
  el.limit.setAttribute('visibility', hasLimit ? 'visible' : 'hidden');
  el.limitLabel.setAttribute('visibility', hasLimit ? 'visible' : 'hidden');
  if (hasLimit) {
    const yLim = px(sy(S.limit));
    for (const [k, v] of Object.entries({ x1: M.l, x2: width - M.r, y1: yLim, y2: yLim })) el.limit.setAttribute(k, v);
    el.limitLabel.setAttribute('x', width - M.r - 2);
    el.limitLabel.setAttribute('y', yLim + 11);
    el.limitLabel.textContent = `fill limit ${num(S.limitPct, 0)} %`;
  }
  const shown = S.now !== null && S.now >= S.span[0] && S.now <= S.span[1];
  el.now.setAttribute('visibility', shown ? 'visible' : 'hidden');
  el.nowLabel.setAttribute('visibility', shown ? 'visible' : 'hidden');
  if (shown) {
    const x = px(sx(S.now));
    for (const [k, v] of Object.entries({ x1: x, x2: x, y1: M.t, y2: HEIGHT - M.b })) el.now.setAttribute(k, v);
    el.nowLabel.setAttribute('x', x + 3);
    el.nowLabel.setAttribute('y', M.t + 8);
  }
  const nothing = !pts.length && !(P && extent(P.expected));
  el.empty.setAttribute('visibility', nothing ? 'visible' : 'hidden');
  el.empty.setAttribute('x', px((M.l + width - M.r) / 2));
  el.empty.setAttribute('y', px((M.t + HEIGHT - M.b) / 2));
  if (tl.cursor !== null && tl.hover.getAttribute('visibility') === 'visible') showReadout(tl, tl.cursor);
}

/** Every time a readout can stop at (the observations' and the plan's), ascending. */
function times(S) {
  const all = [...S.observed.x, ...(S.plan ? S.plan.x : [])];
  return [...new Set(all)].sort((a, b) => a - b);
}

const value = (v) => num(v, digitsFor('volume', 0));
const near = (xs, t) => {
  const i = nearest(xs, t);
  return i >= 0 && Math.abs(xs[i] - t) <= TOLERANCE_MS ? i : -1;
};

/** The readout at the sample nearest ``t`` (ms): its time, the observed value, the plan's
 *  expectation and band, with the guide line and a dot on each value. */
function showReadout(tl, t) {
  const S = tl.series;
  const all = times(S);
  if (!all.length || !tl.sx) return hideReadout(tl);
  const T = all[nearest(all, t)];
  tl.cursor = T;
  const parts = [`${clock(T)} UTC`];
  const dots = [];
  const io = near(S.observed.x, T);
  if (io >= 0 && Number.isFinite(S.observed.y[io])) {
    parts.push(`observed ${value(S.observed.y[io])}`);
    dots.push([S.observed.x[io], S.observed.y[io], TIMELINE.observed]);
  }
  const ip = S.plan ? near(S.plan.x, T) : -1;
  if (ip >= 0 && Number.isFinite(S.plan.expected[ip])) {
    const { expected, lower, upper } = S.plan;
    parts.push(`planned E ${value(expected[ip])} (band ${value(lower[ip])}–${value(upper[ip])})`);
    dots.push([S.plan.x[ip], expected[ip], TIMELINE.planned]);
  }
  tl.readout.textContent = `${parts.join(' · ')} ${UNIT.volume}`;
  tl.div.dataset.readout = new Date(T).toISOString();
  const x = px(tl.sx(T));
  for (const [k, v] of Object.entries({ x1: x, x2: x, y1: M.t, y2: HEIGHT - M.b })) tl.el.guide.setAttribute(k, v);
  tl.el.dots.replaceChildren(...dots.map(([dx, dy, c]) => s('circle', { cx: px(tl.sx(dx)), cy: px(tl.sy(dy)), r: 3.5, fill: c, stroke: '#ffffff', 'stroke-width': 1 })));
  tl.hover.setAttribute('visibility', 'visible');
  return undefined;
}

function hideReadout(tl) {
  tl.hover.setAttribute('visibility', 'hidden');
  tl.readout.textContent = '';
  delete tl.div.dataset.readout;
  tl.cursor = null;
}

function pointAt(tl, ev) {
  if (!tl.sx) return;
  const box = tl.svg.getBoundingClientRect();
  const scale = box.width ? Number(tl.svg.getAttribute('width')) / box.width : 1;
  showReadout(tl, tl.sx.invert((ev.clientX - box.left) * scale));
}

function keyAt(tl, ev) {
  if (ev.key === 'Escape') return hideReadout(tl);
  if (ev.key !== 'ArrowLeft' && ev.key !== 'ArrowRight') return undefined;
  ev.preventDefault();
  const all = times(tl.series);
  if (!all.length) return undefined;
  const i = tl.cursor === null ? (tl.series.now !== null ? nearest(all, tl.series.now) : all.length - 1) : nearest(all, tl.cursor) + (ev.key === 'ArrowLeft' ? -1 : 1);
  return showReadout(tl, all[Math.max(0, Math.min(all.length - 1, i))]);
}

/** Plotly in place of the SVG (on) or the SVG back (off); a failed load says so and stays SVG. */
async function setInteractive(tl, on) {
  tl.toggle.setAttribute('aria-pressed', String(on));
  if (!on) {
    if (tl.plotly) {
      dropInteractive(tl.plotly);
      tl.plotly.remove();
    }
    tl.plotly = null;
    tl.svg.classList.remove('tl-off');
    delete tl.div.dataset.mode;
    render(tl);
    return;
  }
  hideReadout(tl);
  tl.plotly = h('div', { class: 'tl-plotly' });
  tl.svg.classList.add('tl-off');
  tl.div.append(tl.plotly);
  tl.div.dataset.mode = 'interactive';
  try {
    await drawInteractive(tl.plotly, tl.series, HEIGHT);
    tl.div.dataset.interactive = String(Number(tl.div.dataset.interactive || 0) + 1);
  } catch (exc) {
    await setInteractive(tl, false);
    tl.readout.textContent = `The interactive chart could not be opened: ${exc.message}`;
  }
}

/** Draw (or update in place) the timeline of ``tank`` into ``div``; ``args.width``: the box's
 *  width if the caller measured it (the page measures all six at once: one layout, not six). */
export async function drawTimeline(div, args) {
  const tl = div.timeline || (div.timeline = build(div));
  tl.series = timelineSeries(args);
  div.series = tl.series; // what is drawn, in the display units (the browser tests read it)
  tl.head.firstChild.textContent = args.tank;
  tl.svg.setAttribute('aria-label', `timeline of ${args.tank}: observed and planned volume (${UNIT.volume}), maximum and now`);
  render(tl, args.width ?? div.clientWidth);
  div.dataset.drawn = String(Number(div.dataset.drawn || 0) + 1);
  // an interactive copy follows; should Plotly fail here, the refresh (and the SVG) still stand
  if (tl.plotly) await drawInteractive(tl.plotly, tl.series, HEIGHT).catch(() => {});
}
