// Numbers, times and labels, formatted the same way on every page (en-US separators so that
// screenshots, exports and tests read alike on every machine).

import { digitsFor, shown, unit } from './units.js';
import { can, controller } from './vocabulary.js';

const LOCALE = 'en-US';
const formatters = new Map();

function formatter(digits) {
  if (!formatters.has(digits)) {
    formatters.set(
      digits,
      new Intl.NumberFormat(LOCALE, { minimumFractionDigits: digits, maximumFractionDigits: digits }),
    );
  }
  return formatters.get(digits);
}

/** A number with thousands separators and a fixed number of decimals ("-0" never shows). */
export function num(value, digits = 0) {
  if (value === null || value === undefined || !Number.isFinite(Number(value))) return 'n/a';
  let v = Number(Number(value).toFixed(digits));
  if (v === 0) v = 0; // drops the sign of -0
  return formatter(digits).format(v);
}

/** A volume (SI, m3) in the display unit of the network in view (units.js), in whole units as
 *  the paper's tables print them ("22,607"; more decimals for a unit larger than m3: Mgal). */
export const volume = (v) => num(shown(v, 'volume'), digitsFor('volume', 0));

/** A percent change with 4 decimals, as the paper's tables print them. */
export const percent = (v) => num(v, 4);

/** A flow (SI, m3/s) in the display unit of the network in view, 3 decimals. */
export const flow = (v) => num(shown(v, 'flow'), digitsFor('flow', 3));

/** A depth or level (SI, m) in the display unit of the network in view, 2 decimals. */
export const length = (v) => num(shown(v, 'length'), digitsFor('length', 2));

/** A volume per hour (SI, m3/h) in the display unit of volume per hour, whole units. */
export const volumeRate = (v) => num(shown(v, 'volume'), digitsFor('volume', 0));

/** The units shown (volume, flow, length, rain: those of the network in view, units.js). */
export const UNIT = {
  get volume() {
    return unit('volume');
  },
  get flow() {
    return unit('flow');
  },
  get length() {
    return unit('length');
  },
  get rain() {
    return unit('rain');
  },
  setting: '0–1, fraction open',
  time: 'UTC',
};

export function withUnit(text, unit) {
  return `${text} (${unit})`;
}

/** ISO time -> "2005-10-19 20:00 UTC" (UTC, so model time reads as stored). */
export function dateTime(iso, { seconds = false, utc = true } = {}) {
  if (!iso) return '—';
  const ms = typeof iso === 'number' ? iso : parseTime(iso);
  if (!Number.isFinite(ms)) return String(iso);
  const s = new Date(ms).toISOString();
  return `${s.slice(0, 10)} ${s.slice(11, seconds ? 19 : 16)}${utc ? ' UTC' : ''}`;
}

/** Milliseconds since 1970 of an ISO time; a time without zone is taken as UTC (model time). */
export function parseTime(iso) {
  if (typeof iso === 'number') return iso;
  const text = String(iso);
  const zoned = /(Z|[+-]\d\d:?\d\d)$/.test(text);
  return Date.parse(zoned ? text : `${text}Z`);
}

/** Seconds -> "3 d 14 h 05 min" / "2 h 00 min" / "45 s". */
export function duration(seconds) {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return '—';
  const s = Math.round(seconds);
  if (s < 60) return `${s} s`;
  const d = Math.floor(s / 86400);
  const hh = Math.floor((s % 86400) / 3600);
  const mm = Math.floor((s % 3600) / 60);
  const parts = [];
  if (d) parts.push(`${d} d`);
  if (d || hh) parts.push(`${hh} h`);
  parts.push(`${String(mm).padStart(d || hh ? 2 : 1, '0')} min`);
  return parts.join(' ');
}

/** A controller's label, as the registry gives it (GET /vocabulary); its name when unknown. */
export function controllerLabel(c) {
  const known = c ? controller(c) : null;
  return known ? known.label : c || '?';
}

/** The uncertainty bound p as the paper writes it: 0.5 -> "50 %". */
export function boundPercent(p) {
  if (p === null || p === undefined || !Number.isFinite(Number(p))) return 'n/a';
  return `${Number((Number(p) * 100).toFixed(6))} %`;
}

/** A short description of a run's parameters, every one named
 *  ("CC-MPC, γ = 0.9, p = 50 %, a = 1, b = 0, N = 24"). */
export function describeParams(p = {}) {
  const parts = [controllerLabel(p.controller)];
  // what the controller reads: γ and p its chance constraints, a and b (and a seed) its
  // forecast, N its optimization
  if (can(p.controller, 'chance_constrained')) parts.push(`γ = ${p.gamma}`, `p = ${boundPercent(p.bound)}`);
  // b: a flow, in the display unit of the network in view (units.js)
  const b = Number.isFinite(Number(p.offset)) && p.offset !== null ? Number(shown(p.offset, 'flow').toPrecision(6)) : p.offset;
  if (can(p.controller, 'uses_forecast')) parts.push(`a = ${p.scale}`, `b = ${b}`);
  if (can(p.controller, 'optimizer')) parts.push(`N = ${p.horizon}`);
  if (can(p.controller, 'uses_forecast') && p.seed !== null && p.seed !== undefined) parts.push(`seed = ${p.seed}`);
  return parts.join(', ');
}

/** What the symbols of describeParams mean (a title for the element showing them). */
export const PARAM_NAMES = 'γ: confidence level; p: uncertainty bound (σ = p · actual / 3); a: forecast scale; b: forecast offset (m³/s); N: horizon (steps of 5 min)';

export function runLabel(run) {
  return run.label || `#${run.id} ${controllerLabel(run.controller)}`;
}
