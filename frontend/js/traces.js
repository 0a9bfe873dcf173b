// The trace catalogue the API serves (GET /network `traces`: every family a run on the network
// can have; GET /runs/{id} `traces`: the families of that run, with only the names it has).
// The dashboard finds a trace's name and unit here and never builds one from a pattern: the
// names belong to solver/evaluation/traces.py. Units: the catalogue's are SI (what the API
// sends); unitText and shown() give them in the display units of the network in view (units.js).

import { readable, shownUnit, shownValues } from './units.js';

export class TraceCatalogue {
  /** families: [{family, names, by_object, unit, ...}] as the API gives them (null: none). */
  constructor(families) {
    this.families = new Map((families || []).map((f) => [f.family, f]));
  }

  /** Whether any name of family `key` is there. */
  has(key) {
    const f = this.families.get(key);
    return !!f && f.names.length > 0;
  }

  /**
   * The trace name of family `key` for object `item` (a tank, orifice, structure label or
   * inflow point); for a family over no objects, its one name. undefined: there is none.
   */
  name(key, item) {
    const f = this.families.get(key);
    if (!f) return undefined;
    if (!f.by_object) return item === undefined ? f.names[0] : undefined;
    return Object.hasOwn(f.by_object, item) ? f.by_object[item] : undefined;
  }

  /** The names of family `key` for each of `items` that has one, in the order of `items`. */
  names(key, items) {
    return items.map((item) => this.name(key, item)).filter((n) => n !== undefined);
  }

  /** The unit of family `key` as the API names it ("m3", "m3/s", "s", "1"); '' if unknown. */
  unit(key) {
    const f = this.families.get(key);
    return f ? f.unit : '';
  }

  /** The unit family `key`'s values are shown in, for reading ("m³/s"; "cfs" for a network
   *  displayed in US units); see unitText. */
  unitText(key, dimensionless = '') {
    return shownUnit(this.unit(key), dimensionless);
  }

  /** The API's unit of the trace called `name` ('' when no family has it). */
  unitOf(name) {
    if (!this.byName) {
      this.byName = new Map();
      for (const f of this.families.values()) for (const n of f.names) this.byName.set(n, f.unit);
    }
    return this.byName.get(name) || '';
  }

  /** `traces` (GET /runs/{id}/traces) with every series' values in the display units of the
   *  network in view (a copy; the same object when nothing is converted). */
  shown(traces) {
    if (!traces || !traces.series) return traces;
    const series = {};
    for (const [name, s] of Object.entries(traces.series)) series[name] = { ...s, values: shownValues(s.values, this.unitOf(name)) };
    return { ...traces, series };
  }
}

/** An API unit for reading: m3 -> m³, m2 -> m², "1" (dimensionless) -> `dimensionless`. */
export function unitText(unit, dimensionless = '') {
  return readable(unit, dimensionless);
}

/** "quantity (unit)"; just the quantity when there is no unit to show. */
export function axisTitle(quantity, unit) {
  return unit ? `${quantity} (${unit})` : quantity;
}

/** " unit" to append to a number in a hover label ('' for none). */
export function hoverUnit(unit) {
  return unit ? ` ${unit}` : '';
}
