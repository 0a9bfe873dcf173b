// The display units of the network in view: the one place the dashboard converts a number.
//
// Every value the API sends is SI (the network's `units`: length m, area m2, volume m3, flow
// m3/s, rain mm/h) and stays SI in what the dashboard sends back. A network whose description
// says display_units = "us" comes with a `display` block (GET /network, /networks/{name}): per
// dimension the unit to show and `per_unit`, the SI value of one of it (the factors of
// solver/swmm/units.py); shown = value / per_unit, sent = input * per_unit. No factor is written
// here: without a `display` block (an SI network, or before one is known) every factor is 1.
//
// Each page calls useNetwork(network) with the network it shows (app.js resets to SI before a
// page renders); the formatters of format.js, the charts and the forms read the units here.

let units = {}; // dimension -> SI unit, as the API names it ("m3")
let display = {}; // dimension -> {unit, per_unit}
let system = 'si';

/** Show the values of ``network`` (a GET /network answer) in its display units; none: SI. */
export function useNetwork(network) {
  units = (network && network.units) || {};
  display = (network && network.display) || {};
  system = (network && network.display_units) || 'si';
}

/** The display units in use: 'si' or 'us'. */
export function displaySystem() {
  return system;
}

function perUnit(dimension) {
  const d = display[dimension];
  return d && Number.isFinite(d.per_unit) && d.per_unit > 0 ? d.per_unit : 1;
}

/** ``value`` (SI, of ``dimension``: length, area, volume, flow, rain) in the display unit;
 *  null, undefined and non-numbers pass as they are. */
export function shown(value, dimension) {
  if (value === null || value === undefined || !Number.isFinite(Number(value))) return value;
  const f = perUnit(dimension);
  return f === 1 ? Number(value) : Number(value) / f;
}

/** ``value`` (in the display unit of ``dimension``, e.g. typed by the operator) in SI. */
export function toSI(value, dimension) {
  if (value === null || value === undefined || !Number.isFinite(Number(value))) return value;
  const f = perUnit(dimension);
  return f === 1 ? Number(value) : Number(value) * f;
}

/** The unit as the API spells it ("m3", "ft3", "cfs") that ``dimension`` is shown in. */
export function unitName(dimension) {
  const d = display[dimension];
  return d && d.unit ? d.unit : units[dimension] || SI_NAMES[dimension] || '';
}

// the SI spellings of the API (what every value is in) before a network is known
const SI_NAMES = { length: 'm', area: 'm2', volume: 'm3', flow: 'm3/s', rain: 'mm/h' };

/** A unit for reading: m3 -> m³, ft2 -> ft², "1" (dimensionless) -> ``dimensionless``. */
export function readable(unit, dimensionless = '') {
  if (unit === '1') return dimensionless;
  return String(unit || '').replace(/(m|ft)([23])\b/g, (_, b, d) => `${b}${d === '2' ? '²' : '³'}`);
}

/** The unit ``dimension`` is shown in, for reading ("m³", "ft³", "cfs"). */
export function unit(dimension) {
  return readable(unitName(dimension));
}

/** The dimension whose SI unit the API spells ``apiUnit`` ("m3" -> volume); null: none
 *  (seconds, settings: not converted). */
export function dimensionOf(apiUnit) {
  const all = { ...SI_NAMES, ...units };
  const found = Object.keys(all).find((d) => all[d] === apiUnit);
  return found || null;
}

/** The unit a value the API gives in ``apiUnit`` is shown in, for reading. */
export function shownUnit(apiUnit, dimensionless = '') {
  const d = dimensionOf(apiUnit);
  return d ? unit(d) : readable(apiUnit, dimensionless);
}

/** ``values`` (an array in ``apiUnit``) in the display unit (a new array; nulls kept). */
export function shownValues(values, apiUnit) {
  const d = dimensionOf(apiUnit);
  if (!d || perUnit(d) === 1) return values;
  return values.map((v) => shown(v, d));
}

/** Decimals that show a ``dimension`` to about the precision SI shows it with (``digits``
 *  decimals of its SI unit): more when one display unit is larger (Mgal), as many when smaller. */
export function digitsFor(dimension, digits) {
  const f = perUnit(dimension);
  return f > 1 ? digits + Math.ceil(Math.log10(f)) : digits;
}

/** Text the server wrote in SI (an alarm's message: "CSO of 1,234 m3 expected") with each
 *  "<number> m3" and "<number> m3/s" in the display unit; as it is for an SI display. */
export function shownText(text) {
  if (system === 'si' || !text) return text;
  const names = { ...SI_NAMES, ...units };
  return String(text).replace(/(-?\d[\d,]*(?:\.\d+)?) (m3\/s|m3)\b/g, (all, n, u) => {
    const d = dimensionOf(u);
    if (!d || names[d] !== u) return all;
    const v = shown(Number(n.replace(/,/g, '')), d);
    const digits = d === 'flow' ? 3 : 0;
    return `${v.toLocaleString('en-US', { minimumFractionDigits: digits, maximumFractionDigits: digitsFor(d, digits) })} ${unit(d)}`;
  });
}
