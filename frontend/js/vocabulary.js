// The vocabularies the Python side owns (GET /vocabulary): controller names, labels and
// capabilities, run statuses and what each means, outflow limits, solvers, formulations, the
// paper's sweep families, forecast kinds, and every run parameter's default and bounds. app.js
// loads it once before a page renders; pages read it here, synchronously, and spell none of it
// (tests/frontend/test_vocabulary_spelling.py fails on a string literal that does). A network's
// default event is its description's default_event (api.network()).

import { api } from './api.js';

let loaded = null;

/** Fetch the vocabulary once (api.vocabulary() caches it); later calls answer at once. */
export async function loadVocabulary() {
  if (!loaded) loaded = await api.vocabulary();
  return loaded;
}

/** The loaded vocabulary; an error before loadVocabulary() has answered. */
export function vocabulary() {
  if (!loaded) throw new Error('the vocabulary is not loaded yet (app.js loads it before a page renders)');
  return loaded;
}

// --- controllers -----------------------------------------------------------------------------

/** The controller named ``name`` ({name, label, uses_forecast, optimizer, chance_constrained}),
 *  or null for a name the service does not know. */
export function controller(name) {
  return vocabulary().controllers.find((c) => c.name === name) || null;
}

/** The controllers with every given capability (controllersWhere({optimizer: true})). */
export function controllersWhere(capabilities = {}) {
  return vocabulary().controllers.filter((c) => Object.entries(capabilities).every(([k, v]) => c[k] === v));
}

/** Does controller ``name`` have ``capability`` (uses_forecast, optimizer, chance_constrained)? */
export function can(name, capability) {
  const c = controller(name);
  return c !== null && c[capability] === true;
}

/** {value, label} options of a <select> of controllers. */
export function controllerOptions(list = vocabulary().controllers) {
  return list.map((c) => ({ value: c.name, label: c.label }));
}

// --- run statuses ------------------------------------------------------------------------------

function status(name) {
  return vocabulary().run_statuses.find((s) => s.name === name) || null;
}

/** The status names with every given flag (statusesWhere({finished: false}): the active ones). */
export function statusesWhere(flags = {}) {
  return vocabulary()
    .run_statuses.filter((s) => Object.entries(flags).every(([k, v]) => s[k] === v))
    .map((s) => s.name);
}

/** Still to change: queued or running (not finished). */
export const isActive = (name) => status(name) !== null && !status(name).finished;
/** In the queue: no worker has taken it yet. */
export const isWaiting = (name) => status(name) !== null && status(name).waiting;
/** Finished with a result. */
export const isDone = (name) => status(name) !== null && status(name).succeeded;
/** The one status of a finished run with a result (a filter for runs that can be compared). */
export const doneStatus = () => statusesWhere({ succeeded: true })[0];

// --- run parameters ------------------------------------------------------------------------------

/** A run parameter: {type, nullable, default, minimum, maximum, exclusive_minimum,
 *  exclusive_maximum, requirement, description}, as POST /runs validates it. */
export function parameter(name) {
  const p = vocabulary().run_parameters[name];
  if (!p) throw new Error(`the vocabulary has no run parameter ${name}`);
  return p;
}

/** The attributes of an <input type=number> for a run parameter: its bounds (an exclusive bound
 *  as min/max too: the server refuses the bound itself, said by the field's hint), step and
 *  default; ``value`` overrides the default (a plan's own γ). */
export function numberAttrs(name, value) {
  const p = parameter(name);
  const min = p.minimum ?? p.exclusive_minimum;
  const max = p.maximum ?? p.exclusive_maximum;
  const shown = value ?? p.default;
  const dataset = {};
  if (p.exclusive_minimum !== null) dataset.exclusiveMin = String(p.exclusive_minimum);
  if (p.exclusive_maximum !== null) dataset.exclusiveMax = String(p.exclusive_maximum);
  return {
    type: 'number',
    name,
    min: min ?? undefined,
    max: max ?? undefined,
    step: p.type === 'integer' ? 1 : 'any',
    value: shown === null || shown === undefined ? undefined : String(shown),
    required: !p.nullable,
    dataset,
  };
}

/** A parameter's bounds in words: "in (0, 1]", "in [1, 288]", "≥ 0"; '' when it has none. */
export function boundsText(name) {
  const p = parameter(name);
  const lo = p.minimum ?? p.exclusive_minimum;
  const hi = p.maximum ?? p.exclusive_maximum;
  if (lo === null && hi === null) return '';
  if (hi === null) return `${p.minimum !== null ? '≥' : '>'} ${lo}`;
  if (lo === null) return `${p.maximum !== null ? '≤' : '<'} ${hi}`;
  return `in ${p.minimum !== null ? '[' : '('}${lo}, ${hi}${p.maximum !== null ? ']' : ')'}`;
}
