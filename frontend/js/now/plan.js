// The newest plan of the page's network (its settings, how it was made, its expected CSO per
// structure, whether it is stale) and the form that makes a new one. Drawn from the one
// GET /plans/latest of each refresh (js/pages/now.js); the planned volumes are in the tanks'
// timelines and the spills on the schematic, so this part draws no chart of its own.

import { api, ApiError } from '../api.js';
import { field, h, select, showFieldErrors, clearFieldErrors } from '../dom.js';
import { controllerLabel, dateTime, duration, flow, num, parseTime, UNIT, volume } from '../format.js';
import { shown, toSI } from '../units.js';
import { alertBox, errorBox } from '../ui.js';
import { boundsText, can, controllersWhere, numberAttrs, parameter } from '../vocabulary.js';

/** "CC-MPC": the labels of the controllers with the given capabilities. */
const labelsWhere = (capabilities) => controllersWhere(capabilities).map((c) => c.label).join(' / ');

/** The plan form's words for the two run parameters a plan takes (their defaults and bounds are
 *  the vocabulary's: POST /plans validates them as POST /runs does). */
const PLAN_NUMBERS = {
  gamma: { label: 'Confidence γ', hint: () => `${labelsWhere({ chance_constrained: true })} only` },
  horizon: { label: 'Horizon', unit: (network) => `steps of ${num((network.dt || 300) / 60)} min` },
};

export const CSO_THRESHOLD = 0.5; // m3: less than this is numerical noise, not an expected overflow

/** The newest plan's part, or what to do when there is none (``forecasts``: the inflow list). */
export function planSummary(plan, network, forecasts) {
  if (!plan) {
    return [alertBox('info', 'No plan has been made yet.', forecasts.length
      ? 'Make one below from the present tank volumes and the newest forecast.'
      : 'Upload an inflow forecast on the Forecasts page first, then make a plan here.')];
  }
  const alerts = h('div', { class: 'alerts', id: 'plan-alerts' });
  const staleReasons = plan.stale_reasons || [];
  if (plan.stale) {
    // the server's reasons (a newer forecast by issue time, an old forecast, an old plan)
    alerts.append(h('div', { class: 'alert alert-warning', role: 'alert', 'data-kind': 'stale' },
      h('strong', {}, 'Stale plan: '), 'make a new plan before acting on these settings.',
      h('ul', {}, staleReasons.map((w) => h('li', {}, w)))));
  }
  if (plan.fallback) {
    alerts.append(alertBox('danger', 'Fallback settings:', `the optimizer did not solve (status “${plan.status}”), so these are the settings of the safe rule (${network && network.safe_rule ? network.safe_rule.title : 'of the network'}), not an optimized plan.`));
    alerts.lastChild.dataset.kind = 'fallback';
  }
  const cso = plan.total_expected_cso || 0;
  if (cso > CSO_THRESHOLD) {
    const worst = Object.entries(plan.expected_cso).sort((a, b) => b[1] - a[1])[0];
    alerts.append(alertBox('danger', 'This plan expects an overflow:', `${volume(cso)} ${UNIT.volume} of CSO within the next ${duration(plan.horizon * plan.dt)}, most at ${worst[0]} (${volume(worst[1])} ${UNIT.volume}).`));
    alerts.lastChild.dataset.kind = 'cso';
  } else {
    // said plainly, not in green: the headline alone says whether a tank is at risk now
    alerts.append(h('p', { class: 'note', 'data-kind': 'no-cso' }, `This plan expects no CSO (${volume(cso)} ${UNIT.volume}) within the next ${duration(plan.horizon * plan.dt)}.`));
  }
  const notes = plan.warnings.filter((w) => !/^CSO expected/.test(w) && !staleReasons.includes(w));
  if (notes.length) {
    alerts.append(h('div', { class: 'alert alert-warning', role: 'status' }, h('strong', {}, 'Notes from the planner:'), h('ul', {}, notes.map((w) => h('li', {}, w)))));
  }
  const ageS = (Date.now() - parseTime(plan.created_at)) / 1000;
  const fc = forecasts.find((f) => f.id === plan.forecast_id);
  const fcLink = h('a', { href: `#/forecasts?id=${plan.forecast_id}`, id: 'plan-forecast-link' }, `forecast #${plan.forecast_id}${fc && fc.name ? ` (${fc.name})` : ''}`);
  const meta = h('p', { class: 'plan-meta', id: 'plan-meta' },
    h('strong', {}, `Plan #${plan.id}`), ' computed ', h('strong', { id: 'plan-computed' }, dateTime(plan.created_at)), ` (${duration(Math.max(0, ageS))} ago) for `,
    h('strong', {}, dateTime(plan.time)), ' model time by ', controllerLabel(plan.controller),
    can(plan.controller, 'chance_constrained') ? ` with γ = ${plan.gamma}` : '',
    `, horizon ${plan.horizon} steps (${duration(plan.horizon * plan.dt)}), planned on `, fcLink,
    `. Solver: ${plan.status}, ${num(plan.solve_time * 1000, 0)} ms; objective ${plan.objective === null ? 'n/a' : num(plan.objective, 0)}.`);
  const cards = h('div', { class: 'settings-grid', id: 'plan-settings' },
    Object.entries(plan.settings).map(([orifice, value]) => {
      const tank = network.tanks.find((t) => t.orifice === orifice);
      return h('div', { class: 'setting', dataset: { orifice, value: String(value) } },
        h('div', { class: 'setting-name' }, orifice, tank ? h('span', { class: 'muted' }, ` · ${tank.name} outlet`) : null),
        h('div', { class: 'setting-value' }, num(value, 3)),
        h('div', { class: 'setting-pct' }, `${num(value * 100, 1)} % open`),
        h('div', { class: 'muted' }, `planned ${flow(plan.planned_flow[orifice])} ${UNIT.flow}`));
    }));
  const receiving = Object.fromEntries(network.structures.map((st) => [st.label, st.receiving]));
  const table = h('div', { class: 'table-box' }, h('table', { class: 'data compact', id: 'expected-cso-table' },
    h('thead', {}, h('tr', {}, h('th', {}, 'structure'), h('th', {}, 'receiving water'), h('th', { class: 'num' }, `expected CSO (${UNIT.volume})`))),
    h('tbody', {},
      Object.keys(plan.expected_cso).map((st) => h('tr', {}, h('th', { scope: 'row' }, st), h('td', {}, receiving[st] || ''), h('td', { class: 'num' }, volume(plan.expected_cso[st])))),
      h('tr', { class: 'total' }, h('th', { scope: 'row' }, 'Total'), h('td', {}, ''), h('td', { class: 'num' }, volume(cso))))));
  const wrap = h('div', { id: 'plan-summary', dataset: { planId: String(plan.id) } }, alerts, meta, cards,
    h('h3', {}, 'Expected CSO per structure over the horizon'), table);
  return [wrap];
}

/** The form that makes a plan on ``network`` (the page's, the header's choice); ``rows``: the
 *  tanks' volumes now (model.tankRows) as defaults; ``onMade(plan)`` after a plan is made. */
export function planForm(network, plan, rows, forecastList, ctx, onMade) {
  const tankInputs = network.tanks.map((t) => {
    const now = (rows || []).find((r) => r.tank.name === t.name);
    const start = now && now.volume !== null ? now.volume : plan && plan.volumes[t.name] ? plan.volumes[t.name][0] : 0;
    const input = h('input', { type: 'number', name: `volume-${t.name}`, min: 0, max: shown(t.max_volume, 'volume'), step: 'any', value: String(Number(shown(start, 'volume').toFixed(1))), required: true, inputmode: 'decimal' });
    return { tank: t, input, node: field(`${t.name}`, input, { name: `volumes.${t.name}`, unit: `${UNIT.volume}, max ${volume(t.max_volume)}` }) };
  });
  const forecastSel = select({ name: 'forecast_id' }, [
    { value: '', label: 'the newest inflow forecast' },
    ...forecastList.map((f) => ({ value: f.id, label: `#${f.id} ${f.name || ''} · ${dateTime(f.reference_time)} · ${num(f.steps)} steps · ${f.source}` })),
  ], '');
  const timeInput = h('input', { type: 'datetime-local', name: 'time', step: 300 });
  // the controllers that can make a plan (those that optimize), the deterministic ones said so
  const planners = controllersWhere({ optimizer: true });
  const controllerSel = select({ name: 'controller' }, planners.map((c) => ({ value: c.name, label: c.chance_constrained ? c.label : `${c.label} (deterministic)` })), plan ? plan.controller : parameter('controller').default);
  // the newest plan's values, else the run parameters' defaults; their bounds (POST /plans
  // validates gamma and horizon as POST /runs does)
  const numbers = Object.fromEntries(Object.keys(PLAN_NUMBERS).map((name) => [name, h('input', numberAttrs(name, plan ? plan[name] : undefined))]));
  const message = h('div', { class: 'form-message', id: 'plan-message' });
  const submit = h('button', { type: 'submit', class: 'btn primary', id: 'plan-submit' }, 'Make plan');
  const form = h(
    'form',
    { class: 'form', id: 'plan-form', novalidate: true },
    h('fieldset', {}, h('legend', {}, 'Present tank volumes'), h('div', { class: 'grid-6' }, tankInputs.map((t) => t.node))),
    h(
      'div',
      { class: 'grid-4' },
      field('Forecast', forecastSel, { name: 'forecast_id' }),
      field('Plan for', timeInput, { name: 'time', unit: 'UTC, model time', hint: 'empty: the forecast’s start' }),
      field('Controller', controllerSel, { name: 'controller' }),
      ...Object.entries(PLAN_NUMBERS).map(([name, words]) =>
        field(words.label, numbers[name], {
          name,
          hint: words.hint ? `${words.hint()}, ${boundsText(name)}` : undefined,
          unit: words.unit ? words.unit(network) : undefined,
        })),
    ),
    h('div', { class: 'actions' }, submit),
    message,
  );
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    message.replaceChildren();
    const body = {
      // typed in the display unit (units.js); sent in SI
      volumes: Object.fromEntries(tankInputs.map((t) => [t.tank.name, toSI(Number(t.input.value), 'volume')])),
      controller: controllerSel.value,
      gamma: Number(numbers.gamma.value),
      horizon: Number(numbers.horizon.value),
    };
    if (forecastSel.value) body.forecast_id = Number(forecastSel.value);
    if (timeInput.value) body.time = `${timeInput.value.length === 16 ? `${timeInput.value}:00` : timeInput.value}Z`;
    submit.disabled = true;
    submit.textContent = 'Planning…';
    try {
      const made = await api.createPlan(body);
      if (!ctx.alive()) return;
      message.append(h('p', { class: 'ok', id: 'plan-made', dataset: { planId: String(made.id) } }, `Plan #${made.id} made; shown above.`));
      await onMade(made);
    } catch (exc) {
      if (!ctx.alive()) return;
      const rest = exc instanceof ApiError ? showFieldErrors(form, exc.problems) : [];
      if (!(exc instanceof ApiError) || exc.status !== 422 || rest.length) message.append(errorBox(exc));
    } finally {
      submit.disabled = false;
      submit.textContent = 'Make plan';
    }
  });
  form.dataset.network = network.name;
  return [h('p', { class: 'note' }, `One ${planners.map((c) => c.label).join(' or ')} solve on network ${network.name} (the one chosen in the header) from the present tank volumes and a forecast; it takes a fraction of a second.`), form];
}
