// The latest plan (its settings, planned volumes, expected CSO and forecast) and the form that
// makes a new one: the part of the Now page that works without live operations.

import { api, ApiError } from '../api.js';
import { drawExpectedCso } from '../charts/expected_cso.js';
import { drawForecastBands } from '../charts/forecast_bands.js';
import { drawPlanVolumes } from '../charts/plan_volumes.js';
import { chartDiv } from '../charts/common.js';
import { field, h, select, showFieldErrors, clearFieldErrors } from '../dom.js';
import { controllerLabel, dateTime, duration, flow, num, parseTime, volume } from '../format.js';
import { truncatedQuantile } from '../stats.js';
import { alertBox, errorBox, kvTable, section } from '../ui.js';

export const CSO_THRESHOLD = 0.5; // m3: less than this is numerical noise, not an expected overflow

/** The newest plan of the chosen network (``network``: of that one), null when there is none. */
export async function latestOrNull(network) {
  try {
    return await (network ? api.latestPlanOf(network) : api.latestPlan());
  } catch (exc) {
    if (exc instanceof ApiError && exc.status === 404) return null;
    throw exc;
  }
}

export async function renderPlanPart(root, ctx, rerender) {
  const [network, plan, fcPage] = await Promise.all([
    api.network(),
    latestOrNull(),
    api.forecasts({ kind: 'inflow', limit: 100 }),
  ]);
  if (!ctx.alive()) return null;
  const forecastList = fcPage.items;
  if (!plan) {
    root.append(
      alertBox('info', 'No plan has been made yet.', forecastList.length
        ? 'Make one below from the present tank volumes and the newest forecast.'
        : 'Upload an inflow forecast on the Forecasts page first, then make a plan here.'),
    );
  } else {
    renderPlan(root, plan, network, forecastList);
  }
  root.append(planForm(network, plan, forecastList, ctx, rerender));
  return plan;
}

function renderPlan(root, plan, network, forecastList) {
  const alerts = h('div', { class: 'alerts', id: 'plan-alerts' });
  const staleReasons = plan.stale_reasons || [];
  const ageS = (Date.now() - parseTime(plan.created_at)) / 1000;
  if (plan.stale) {
    // the server's reasons (a newer forecast by issue time, an old forecast, an old plan)
    alerts.append(h('div', { class: 'alert alert-warning', role: 'alert', 'data-kind': 'stale' },
      h('strong', {}, 'Stale plan: '), 'make a new plan before acting on these settings.',
      h('ul', {}, staleReasons.map((w) => h('li', {}, w)))));
  }
  if (plan.fallback) {
    alerts.append(alertBox('danger', 'Fallback settings:', `the optimizer did not solve (status “${plan.status}”), so these are the safe base-case settings, not an optimized plan.`));
    alerts.lastChild.dataset.kind = 'fallback';
  }
  const cso = plan.total_expected_cso || 0;
  if (cso > CSO_THRESHOLD) {
    const worst = Object.entries(plan.expected_cso).sort((a, b) => b[1] - a[1])[0];
    alerts.append(alertBox('danger', 'Overflow expected:', `${volume(cso)} m³ of CSO within the next ${duration(plan.horizon * plan.dt)}, most at ${worst[0]} (${volume(worst[1])} m³).`));
    alerts.lastChild.dataset.kind = 'cso';
  } else {
    alerts.append(alertBox('ok', 'No overflow expected', `within the next ${duration(plan.horizon * plan.dt)}.`));
  }
  const notes = plan.warnings.filter((w) => !/^CSO expected/.test(w) && !staleReasons.includes(w));
  if (notes.length) {
    alerts.append(h('div', { class: 'alert alert-warning', role: 'status' }, h('strong', {}, 'Notes from the planner:'), h('ul', {}, notes.map((w) => h('li', {}, w)))));
  }
  root.append(alerts);

  const fc = forecastList.find((f) => f.id === plan.forecast_id);
  const fcLink = h('a', { href: `#/forecasts?id=${plan.forecast_id}`, id: 'plan-forecast-link' }, `forecast #${plan.forecast_id}${fc && fc.name ? ` (${fc.name})` : ''}`);
  root.append(
    section(
      `Recommended settings · plan #${plan.id}`,
      h(
        'p',
        { class: 'plan-meta', id: 'plan-meta' },
        'Computed ', h('strong', { id: 'plan-computed' }, dateTime(plan.created_at)), ` (${duration(ageS)} ago) for `,
        h('strong', {}, dateTime(plan.time)), ' model time by ', controllerLabel(plan.controller),
        plan.controller === 'ccmpc' ? ` with γ = ${plan.gamma}` : '',
        `, horizon ${plan.horizon} steps (${duration(plan.horizon * plan.dt)}), planned on `, fcLink,
        `. Solver: ${plan.status}, ${num(plan.solve_time * 1000, 0)} ms.`,
      ),
      h(
        'div',
        { class: 'settings-grid', id: 'plan-settings' },
        Object.entries(plan.settings).map(([orifice, value]) => {
          const tank = network.tanks.find((t) => t.orifice === orifice);
          return h(
            'div',
            { class: 'setting', dataset: { orifice, value: String(value) } },
            h('div', { class: 'setting-name' }, orifice, tank ? h('span', { class: 'muted' }, ` · ${tank.name} outlet`) : null),
            h('div', { class: 'setting-value' }, num(value, 3)),
            h('div', { class: 'setting-pct' }, `${num(value * 100, 1)} % open`),
            h('div', { class: 'muted' }, `planned ${flow(plan.planned_flow[orifice])} m³/s`),
          );
        }),
      ),
    ),
  );

  const chance = plan.controller === 'ccmpc';
  const q = chance ? truncatedQuantile(plan.gamma) : 1;
  const bandLabel = chance
    ? `E ± Q(γ)·σ, γ = ${plan.gamma}, Q = ${num(q, 2)}`
    : 'E ± σ (MPC plans on E only)';
  const volumesDiv = chartDiv('chart-plan-volumes');
  root.append(
    section(
      'Planned tank volumes over the horizon',
      h('p', { class: 'note' }, chance
        ? `Line: the expected volume E. Band: E ± Q(γ)·σ with σ the standard deviation the plan propagated from the forecast and Q(γ) = ${num(q, 2)} the γ = ${plan.gamma} quantile of the truncated normal (solver/chance.py); its upper edge is the volume not exceeded with probability γ, which the CC-MPC keeps below the maximum (dashed).`
        : 'Line: the expected volume E. Band: ± one standard deviation σ of the forecast propagated through the tanks (the MPC plans on E only). Dashed: the maximum volume.'),
      volumesDiv,
    ),
  );
  drawPlanVolumes(volumesDiv, plan, { q, bandLabel });

  const csoDiv = chartDiv('chart-expected-cso');
  const structures = Object.keys(plan.expected_cso);
  const receiving = Object.fromEntries(network.structures.map((s) => [s.label, s.receiving]));
  root.append(
    section(
      'Expected CSO per structure over the horizon',
      h(
        'div',
        { class: 'split' },
        csoDiv,
        h(
          'table',
          { class: 'data', id: 'expected-cso-table' },
          h('thead', {}, h('tr', {}, h('th', {}, 'structure'), h('th', {}, 'receiving water'), h('th', { class: 'num' }, 'expected CSO (m³)'))),
          h(
            'tbody',
            {},
            structures.map((s) => h('tr', {}, h('th', { scope: 'row' }, s), h('td', {}, receiving[s] || ''), h('td', { class: 'num' }, volume(plan.expected_cso[s])))),
            h('tr', { class: 'total' }, h('th', { scope: 'row' }, 'Total'), h('td', {}, ''), h('td', { class: 'num' }, volume(cso))),
          ),
        ),
      ),
    ),
  );
  drawExpectedCso(csoDiv, plan.expected_cso);

  const names = Object.keys(plan.forecast_mean || {});
  if (names.length) {
    const t0 = parseTime(plan.time);
    const n = plan.forecast_mean[names[0]].length;
    const fcDiv = chartDiv('chart-plan-forecast');
    root.append(
      section(
        'The forecast it was planned on',
        h('p', { class: 'note' }, 'The part of ', h('a', { href: `#/forecasts?id=${plan.forecast_id}` }, `forecast #${plan.forecast_id}`), ' the plan used: expectation E and the band E ± σ, per inflow point.'),
        fcDiv,
      ),
    );
    drawForecastBands(fcDiv, {
      x: Array.from({ length: n }, (_, k) => t0 + k * plan.dt * 1000),
      unit: 'm3/s',
      series: Object.fromEntries(names.map((w) => [w, { mean: plan.forecast_mean[w], std: plan.forecast_std[w] }])),
      height: 420,
    });
  }
  root.append(
    section(
      'Plan details',
      kvTable([
        ['objective', plan.objective === null ? 'n/a' : num(plan.objective, 0)],
        ['expected CSO, total', volume(cso), 'm³'],
        ['time step', num(plan.dt), 's'],
        ...Object.entries(plan.planned_flow).map(([o, v]) => [`planned outflow ${o} now`, flow(v), 'm³/s']),
      ]),
    ),
  );
}

function planForm(network, plan, forecastList, ctx, rerender) {
  const tankInputs = network.tanks.map((t) => {
    const start = plan && plan.volumes[t.name] ? plan.volumes[t.name][0] : 0;
    const input = h('input', { type: 'number', name: `volume-${t.name}`, min: 0, max: t.max_volume, step: 'any', value: String(Number(start.toFixed(1))), required: true, inputmode: 'decimal' });
    return { tank: t, input, node: field(`${t.name}`, input, { name: `volumes.${t.name}`, unit: `m³, max ${num(t.max_volume)}` }) };
  });
  const forecastSel = select({ name: 'forecast_id' }, [
    { value: '', label: 'the newest inflow forecast' },
    ...forecastList.map((f) => ({ value: f.id, label: `#${f.id} ${f.name || ''} · ${dateTime(f.reference_time)} · ${num(f.steps)} steps · ${f.source}` })),
  ], '');
  const timeInput = h('input', { type: 'datetime-local', name: 'time', step: 300 });
  const controllerSel = select({ name: 'controller' }, [{ value: 'ccmpc', label: 'CC-MPC' }, { value: 'mpc', label: 'MPC (deterministic)' }], plan ? plan.controller : 'ccmpc');
  const gammaInput = h('input', { type: 'number', name: 'gamma', min: 0.01, max: 1, step: 0.01, value: String(plan ? plan.gamma : 0.9), required: true });
  const horizonInput = h('input', { type: 'number', name: 'horizon', min: 1, max: 288, step: 1, value: String(plan ? plan.horizon : 24), required: true });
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
      field('Confidence γ', gammaInput, { name: 'gamma', hint: 'CC-MPC only, in (0, 1]' }),
      field('Horizon', horizonInput, { name: 'horizon', unit: 'steps of 5 min' }),
    ),
    h('div', { class: 'actions' }, submit),
    message,
  );
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    message.replaceChildren();
    const body = {
      volumes: Object.fromEntries(tankInputs.map((t) => [t.tank.name, Number(t.input.value)])),
      controller: controllerSel.value,
      gamma: Number(gammaInput.value),
      horizon: Number(horizonInput.value),
    };
    if (forecastSel.value) body.forecast_id = Number(forecastSel.value);
    if (timeInput.value) body.time = `${timeInput.value.length === 16 ? `${timeInput.value}:00` : timeInput.value}Z`;
    submit.disabled = true;
    submit.textContent = 'Planning…';
    try {
      await api.createPlan(body);
      if (!ctx.alive()) return;
      await rerender();
      window.scrollTo(0, 0);
    } catch (exc) {
      if (!ctx.alive()) return;
      const rest = exc instanceof ApiError ? showFieldErrors(form, exc.problems) : [];
      if (!(exc instanceof ApiError) || exc.status !== 422 || rest.length) message.append(errorBox(exc));
    } finally {
      submit.disabled = false;
      submit.textContent = 'Make plan';
    }
  });
  return section('Make a new plan', h('p', { class: 'note' }, 'One CC-MPC (or MPC) solve from the present tank volumes and a forecast; it takes a fraction of a second.'), form);
}
