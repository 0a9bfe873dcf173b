// Colours: one per scenario (by its position in a comparison, the reference first), and one per
// element of the network so that T2, its orifice V2 and its overflow read alike on every chart.

// Okabe-Ito (colour-blind safe), then Tableau 10 for longer comparisons.
export const SCENARIO = [
  '#222222', '#0072B2', '#D55E00', '#009E73', '#CC79A7', '#E69F00', '#56B4E9', '#8C564B',
  '#7F7F7F', '#BCBD22', '#17BECF', '#9467BD', '#1F77B4', '#FF7F0E', '#2CA02C', '#D62728',
];

export function scenarioColor(i) {
  return SCENARIO[((i % SCENARIO.length) + SCENARIO.length) % SCENARIO.length];
}

const ELEMENT = {
  T1: '#1F77B4',
  T2: '#FF7F0E',
  T3: '#2CA02C',
  T4: '#D62728',
  T5: '#9467BD',
  T6: '#8C564B',
  P7: '#E377C2',
  P8: '#7F7F7F',
  P9: '#BCBD22',
  P10: '#17BECF',
  w1: '#1F77B4',
  w2: '#FF7F0E',
  w3: '#2CA02C',
  w4: '#D62728',
  w5: '#9467BD',
  w6: '#8C564B',
  RG1: '#1F77B4',
  RG2: '#FF7F0E',
  RG3: '#2CA02C',
  RG4: '#D62728',
};

/** Colour of a tank (T2), its orifice (V2), a pipe CSO (P7), an inflow (w2) or a gauge. */
export function elementColor(name, fallbackIndex = 0) {
  if (ELEMENT[name]) return ELEMENT[name];
  const m = /^V(\d+)$/.exec(name);
  if (m && ELEMENT[`T${m[1]}`]) return ELEMENT[`T${m[1]}`];
  return scenarioColor(fallbackIndex + 1);
}

export const MAX_LINE = '#B00020';

/** The Now page's timelines (now/timeline.js, light SVG, and its interactive Plotly copy):
 *  the observations, the plan (its expectation, its band in this colour at 0.18), "now" and
 *  the tank's fill limit (the fill_high alarm's, dotted; the maximum is MAX_LINE, dashed). */
export const TIMELINE = { observed: '#1f2933', planned: '#0b5394', now: '#8a5a00', limit: '#d89b00' };

/** '#rrggbb' -> 'rgba(r,g,b,a)'. */
export function alpha(hex, a) {
  const v = hex.replace('#', '');
  const r = parseInt(v.slice(0, 2), 16);
  const g = parseInt(v.slice(2, 4), 16);
  const b = parseInt(v.slice(4, 6), 16);
  return `rgba(${r},${g},${b},${a})`;
}
