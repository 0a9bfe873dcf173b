// The numbers of a light SVG chart (the Now page's timelines, now/timeline.js): linear scales,
// "nice" value ticks, UTC time ticks and the paths of lines and bands, with a gap wherever a
// value is missing (null, undefined, NaN). Pure functions of numbers: no DOM, no Plotly; tested
// in the browser on the served module (tests/frontend/test_now_model.py).

import { num } from '../format.js';

/** Pixel coordinates with one decimal: short path strings, no visible rounding. */
export const px = (v) => Math.round(v * 10) / 10;

const finite = (v) => v !== null && v !== undefined && Number.isFinite(v);

/** [min, max] of the finite numbers of ``values`` (any number of arrays); null: none. */
export function extent(...arrays) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const a of arrays) {
    for (const v of a || []) {
      if (!finite(v)) continue;
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  return lo <= hi ? [lo, hi] : null;
}

/** The linear map of ``[d0, d1]`` onto ``[r0, r1]`` (with .invert); an empty domain (d0 ==
 *  d1) maps every value to the middle of the range. */
export function linear([d0, d1], [r0, r1]) {
  const span = d1 - d0;
  const f = (v) => (span === 0 ? (r0 + r1) / 2 : r0 + ((v - d0) * (r1 - r0)) / span);
  f.invert = (p) => (r1 === r0 ? d0 : d0 + ((p - r0) * span) / (r1 - r0));
  f.domain = [d0, d1];
  f.range = [r0, r1];
  return f;
}

/** About ``count`` ticks at 1, 2 or 5 times a power of ten within [lo, hi]: {step, ticks}.
 *  An empty or reversed range (hi <= lo) or one not finite gives the one tick lo (or none). */
export function niceTicks(lo, hi, count = 5) {
  if (!finite(lo) || !finite(hi)) return { step: 0, ticks: [] };
  if (hi <= lo) return { step: 0, ticks: [lo] };
  const rough = (hi - lo) / Math.max(1, count);
  const mag = 10 ** Math.floor(Math.log10(rough));
  const norm = rough / mag;
  const step = (norm < 1.5 ? 1 : norm < 3 ? 2 : norm < 7 ? 5 : 10) * mag;
  const ticks = [];
  const eps = step * 1e-9;
  for (let k = Math.ceil((lo - eps) / step); k * step <= hi + eps; k += 1) ticks.push(Number((k * step).toPrecision(12)));
  return { step, ticks };
}

/** A value tick's label: as many decimals as the step needs, thousands with "k" once the
 *  ticks reach 10,000 (as Plotly prints them: 20k, 2.5k). */
export function tickLabel(v, step, top = Math.abs(v)) {
  if (top >= 10000) {
    const s = step / 1000;
    const digits = s >= 1 || s === 0 ? 0 : Math.min(3, Math.ceil(-Math.log10(s) - 1e-9));
    return v === 0 ? '0' : `${num(v / 1000, digits)}k`;
  }
  const digits = step >= 1 || step === 0 ? 0 : Math.min(6, Math.ceil(-Math.log10(step) - 1e-9));
  return num(v, digits);
}

const MINUTE = 60000;
const TIME_STEPS = [1, 2, 5, 10, 15, 30, 60, 120, 180, 360, 720, 1440, 2880, 10080].map((m) => m * MINUTE);

/** Ticks of a UTC time axis over [t0, t1] (ms since 1970) at a round step (1 min .. 1 week)
 *  with at most ``count`` of them: {step, ticks}. */
export function timeTicks(t0, t1, count = 6) {
  if (!finite(t0) || !finite(t1)) return { step: 0, ticks: [] };
  if (t1 <= t0) return { step: 0, ticks: [t0] };
  const step = TIME_STEPS.find((s) => (t1 - t0) / s <= count) || TIME_STEPS[TIME_STEPS.length - 1];
  const ticks = [];
  for (let t = Math.ceil(t0 / step) * step; t <= t1; t += step) ticks.push(t);
  return { step, ticks };
}

/** "HH:MM" of a UTC time (ms). */
export function clock(ms) {
  return new Date(ms).toISOString().slice(11, 16);
}

/** "YYYY-MM-DD" of a UTC time (ms). */
export function day(ms) {
  return new Date(ms).toISOString().slice(0, 10);
}

/** The runs of consecutive indices where every one of ``arrays`` has a finite value (x
 *  included): [[i0, i1], ...] inclusive. */
export function runs(...arrays) {
  const n = Math.min(...arrays.map((a) => a.length));
  const out = [];
  let start = -1;
  for (let i = 0; i <= n; i += 1) {
    const ok = i < n && arrays.every((a) => finite(a[i]));
    if (ok && start < 0) start = i;
    if (!ok && start >= 0) {
      out.push([start, i - 1]);
      start = -1;
    }
  }
  return out;
}

/** The SVG path of the line through (xs[i], ys[i]) in scales sx, sy, broken where a value is
 *  missing; a point alone between gaps is a zero-length segment (a dot with round caps).
 *  '' for no finite point. */
export function linePath(xs, ys, sx, sy) {
  return runs(xs, ys)
    .map(([a, b]) => {
      const parts = [`M${px(sx(xs[a]))},${px(sy(ys[a]))}`];
      if (a === b) parts.push('h0');
      for (let i = a + 1; i <= b; i += 1) parts.push(`L${px(sx(xs[i]))},${px(sy(ys[i]))}`);
      return parts.join('');
    })
    .join('');
}

/** The SVG path of the band between lo[i] and hi[i]: one closed polygon per run of indices
 *  where both are there (a run of one index is a vertical stroke of no area). '' for none. */
export function bandPath(xs, lo, hi, sx, sy) {
  return runs(xs, lo, hi)
    .map(([a, b]) => {
      const top = [];
      const bottom = [];
      for (let i = a; i <= b; i += 1) {
        top.push(`${px(sx(xs[i]))},${px(sy(hi[i]))}`);
        bottom.push(`${px(sx(xs[i]))},${px(sy(lo[i]))}`);
      }
      return `M${top.join('L')}L${bottom.reverse().join('L')}Z`;
    })
    .join('');
}

/** The index of the x in ``xs`` (ascending) nearest to ``x``; -1 for an empty array. */
export function nearest(xs, x) {
  if (!xs.length) return -1;
  let lo = 0;
  let hi = xs.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] <= x) lo = mid;
    else hi = mid;
  }
  return Math.abs(xs[hi] - x) < Math.abs(xs[lo] - x) ? hi : lo;
}
