// Runs: closed-loop runs and sweeps with their status and a live progress bar while they run
// (polled), a form to launch a run or one of the paper's sweep families, and a selection to
// compare.

import { api, ApiError, canWrite } from '../api.js';
import { clearFieldErrors, field, h, select, showFieldErrors } from '../dom.js';
import { dateTime, describeParams, duration, num, runLabel } from '../format.js';
import { errorBox, loading, pager, progressBar, readOnlyNote, section, statusBadge } from '../ui.js';
import { shown, toSI, unit, useNetwork } from '../units.js';
import { boundsText, controllerOptions, controllersWhere, doneStatus, isActive, isDone, numberAttrs, parameter, statusesWhere, vocabulary } from '../vocabulary.js';

export const title = 'Runs';

const PAGE = 25;

export async function render(root, ctx) {
  root.replaceChildren(h('h1', {}, 'Runs'), loading());
  // the chosen network's description: its events and its default event
  const [network, fcPage, writable] = await Promise.all([api.network(), api.forecasts({ kind: 'inflow', limit: 100 }), canWrite()]);
  if (!ctx.alive()) return;
  useNetwork(network); // its display units (units.js)
  const { events } = network;
  const state = { offset: 0, status: '', controller: '', event: '', chosen: [], runs: [], sweeps: [] };
  const runsBox = h('div', { id: 'runs-list' }, loading());
  const sweepsBox = h('div', { id: 'sweeps-list' });
  const compareBtn = h('button', { type: 'button', class: 'btn primary', id: 'compare-selected', disabled: true }, 'Compare selected');
  compareBtn.addEventListener('click', () => {
    window.location.hash = `#/compare?runs=${state.chosen.join(',')}`;
  });
  root.replaceChildren(
    h('h1', {}, 'Runs'),
    writable
      ? launchCard(network, fcPage.items, ctx, async (what) => {
          state.offset = 0;
          await refresh();
          return what;
        })
      : readOnlyNote('Launching runs and sweeps'),
    section('Closed-loop runs', h('div', { class: 'toolbar' }, filters(state, events, () => refresh()), h('span', { class: 'spacer' }), compareBtn), runsBox),
    section('Sweeps', sweepsBox),
  );

  function updateCompareButton() {
    compareBtn.disabled = state.chosen.length < 1;
    compareBtn.textContent = state.chosen.length
      ? `Compare selected (${state.chosen.map((id) => `#${id}`).join(', ')}; first = reference)`
      : 'Compare selected';
  }

  async function refresh() {
    const [page, sweeps] = await Promise.all([
      api.runs({ limit: PAGE, offset: state.offset, status: state.status, controller: state.controller, event: state.event }),
      api.sweeps({ limit: 10 }),
    ]);
    if (!ctx.alive()) return;
    state.runs = page.items;
    state.sweeps = sweeps.items;
    runsBox.replaceChildren(runsTable(page.items, state, updateCompareButton), pager(page, (off) => {
      state.offset = off;
      refresh();
    }));
    sweepsBox.replaceChildren(sweepsTable(sweeps.items));
    updateCompareButton();
  }

  // live progress: the active jobs every second, the whole list every 10 s
  let ticks = 0;
  ctx.every(1000, async () => {
    ticks += 1;
    let finished = false;
    const active = state.runs.filter((r) => isActive(r.status));
    if (active.length > 4) {
      await refresh(); // many at once (a sweep): one request for the list, not one per job
      return true;
    }
    for (const run of active) {
      const job = await api.job(run.id);
      if (!ctx.alive()) return false;
      const node = runsBox.querySelector(`tr[data-id="${run.id}"] .progress`);
      if (node) node.replaceWith(progressBar(job));
      const badge = runsBox.querySelector(`tr[data-id="${run.id}"] .badge`);
      if (badge && badge.dataset.status !== job.status) badge.replaceWith(statusBadge(job.status));
      if (!isActive(job.status)) finished = true;
      run.status = job.status;
    }
    for (const sw of state.sweeps.filter((s) => isActive(s.status))) {
      const fresh = await api.sweep(sw.id);
      if (!ctx.alive()) return false;
      const node = sweepsBox.querySelector(`tr[data-id="${sw.id}"] .progress`);
      if (node) node.replaceWith(progressBar({ ...fresh, sim_time: 0 }));
      const counts = sweepsBox.querySelector(`tr[data-id="${sw.id}"] .counts`);
      if (counts) counts.textContent = countsText(fresh.counts);
      if (!isActive(fresh.status)) finished = true;
    }
    if (finished || ticks % 10 === 0) await refresh();
    return true;
  });

  await refresh();
}

function filters(state, events, onChange) {
  const status = select({ 'aria-label': 'status' }, [{ value: '', label: 'any status' }, ...statusesWhere()], state.status);
  const controller = select({ 'aria-label': 'controller' }, [{ value: '', label: 'any controller' }, ...controllerOptions()], state.controller);
  const event = select({ 'aria-label': 'event' }, [{ value: '', label: 'any event' }, ...events.map((e) => e.name)], state.event);
  for (const [el, key] of [[status, 'status'], [controller, 'controller'], [event, 'event']]) {
    el.addEventListener('change', () => {
      state[key] = el.value;
      state.offset = 0;
      onChange();
    });
  }
  return h('div', { class: 'filters' }, status, controller, event);
}

function runsTable(runs, state, onChoose) {
  if (!runs.length) return h('p', { class: 'empty' }, 'No runs match. Launch one above.');
  return h(
    'table',
    { class: 'data', id: 'runs-table' },
    h('thead', {}, h('tr', {}, h('th', { title: 'choose for comparison' }, 'compare'), ['id', 'run', 'event', 'status', 'progress', 'created (UTC)', 'wall time', ''].map((c) => h('th', { class: c === 'id' ? 'num' : '' }, c)))),
    h(
      'tbody',
      {},
      runs.map((r) => {
        const box = h('input', { type: 'checkbox', 'aria-label': `compare run ${r.id}`, checked: state.chosen.includes(r.id), disabled: !isDone(r.status) && !state.chosen.includes(r.id) });
        box.addEventListener('change', () => {
          if (box.checked) state.chosen.push(r.id);
          else state.chosen = state.chosen.filter((x) => x !== r.id);
          onChoose();
        });
        const cancel = isActive(r.status)
          ? h('button', {
              type: 'button',
              class: 'btn small',
              onclick: async (e) => {
                e.target.disabled = true;
                try {
                  await api.cancelJob(r.id);
                } catch (exc) {
                  e.target.replaceWith(errorBox(exc));
                }
              },
            }, 'Cancel')
          : null;
        return h(
          'tr',
          { dataset: { id: r.id, status: r.status } },
          h('td', {}, box),
          h('td', { class: 'num' }, h('a', { href: `#/runs/${r.id}` }, `#${r.id}`)),
          h('td', {}, h('a', { href: `#/runs/${r.id}` }, runLabel(r)), h('div', { class: 'muted small' }, describeParams(r.params), r.forecast_id ? ` · forecast #${r.forecast_id}` : '', r.sweep_id ? ` · sweep #${r.sweep_id}` : '')),
          h('td', {}, r.event || '—'),
          h('td', {}, statusBadge(r.status)),
          h('td', { class: 'progress-cell' }, progressBar(r)),
          h('td', {}, dateTime(r.created_at, { utc: false })),
          h('td', { class: 'num' }, r.timings && r.timings.wall_s ? duration(r.timings.wall_s) : '—'),
          h('td', {}, h('a', { class: 'btn small', href: `#/runs/${r.id}` }, 'Detail'), ' ', cancel),
        );
      }),
    ),
  );
}

/** "3 of 22 done, 2 running, 17 queued": a sweep's members by status (the API's counts). */
function countsText(c) {
  const total = Object.values(c).reduce((a, b) => a + b, 0);
  const done = doneStatus();
  const parts = [`${num(c[done] || 0)} of ${num(total)} ${done}`];
  for (const s of statusesWhere({ succeeded: false })) if (c[s]) parts.push(`${num(c[s])} ${s}`);
  return parts.join(', ');
}

function sweepsTable(sweeps) {
  if (!sweeps.length) return h('p', { class: 'empty' }, 'No sweeps yet.');
  return h(
    'table',
    { class: 'data', id: 'sweeps-table' },
    h('thead', {}, h('tr', {}, ['id', 'sweep', 'family', 'status', 'progress', 'members', 'created (UTC)', ''].map((c) => h('th', {}, c)))),
    h(
      'tbody',
      {},
      sweeps.map((s) =>
        h(
          'tr',
          { dataset: { id: s.id, status: s.status } },
          h('td', { class: 'num' }, `#${s.id}`),
          h('td', {}, s.name, h('div', { class: 'muted small' }, s.title)),
          h('td', {}, s.family),
          h('td', {}, statusBadge(s.status)),
          h('td', { class: 'progress-cell' }, progressBar({ ...s, sim_time: 0 })),
          h('td', { class: 'counts' }, countsText(s.counts)),
          h('td', {}, dateTime(s.created_at, { utc: false })),
          h('td', {}, h('a', { class: 'btn small', href: `#/compare?sweep=${s.id}` }, 'Tables')),
        ),
      ),
    ),
  );
}

// --- launch ----------------------------------------------------------------------------------------

/** The launch form's words for each numeric run parameter; its name, default and bounds are the
 *  vocabulary's (run_parameters: what POST /runs validates). ``needs``: the capability of the
 *  controllers that read it (shown in its hint). */
const NUMBERS = {
  gamma: { label: 'Confidence level γ (gamma)', needs: 'chance_constrained' },
  bound: { label: 'Uncertainty bound p', hint: 'σ = p · actual / 3; 0.5 = 50 %', needs: 'chance_constrained' },
  scale: { label: 'Scale a', hint: 'E = a · actual', needs: 'uses_forecast' },
  offset: { label: 'Offset b', unit: () => unit('flow'), needs: 'uses_forecast', dimension: 'flow' },
  horizon: { label: 'Horizon N', needs: 'optimizer' },
  seed: { label: 'Seed', hint: 'draw E with this seed', needs: 'uses_forecast' },
};

/** A parameter's value (SI) as its field shows it: a flow in the display unit (units.js). */
function inDisplay(name, value) {
  const dim = NUMBERS[name] && NUMBERS[name].dimension;
  return dim && value !== null && value !== undefined ? Number(shown(value, dim).toPrecision(6)) : value;
}

/** "MPC / CC-MPC": the labels of the controllers with ``capability``. */
const labelsOf = (capability) => controllersWhere({ [capability]: true }).map((c) => c.label).join(' / ');

function launchCard(network, forecasts, ctx, onQueued) {
  const kindRun = h('input', { type: 'radio', name: 'what', value: 'run', id: 'launch-run', checked: true });
  const kindSweep = h('input', { type: 'radio', name: 'what', value: 'sweep', id: 'launch-sweep' });
  const eventOpts = network.events.map((e) => ({ value: e.name, label: `${e.name} · ${e.start.slice(0, 10)} · ${duration(e.duration_s)}` }));
  const vocab = vocabulary();
  const numbers = Object.fromEntries(Object.keys(NUMBERS).map((name) => [name, h('input', { ...numberAttrs(name, inDisplay(name, parameter(name).default)), id: `run-${name}`, placeholder: parameter(name).nullable ? 'none' : undefined })]));
  const numberField = (name) => {
    const words = NUMBERS[name];
    const shownAs = name === 'horizon' ? `steps of ${num(network.dt / 60)} min` : typeof words.unit === 'function' ? words.unit() : words.unit;
    const hint = [labelsOf(words.needs), words.hint, boundsText(name)].filter(Boolean).join(', ');
    return field(words.label, numbers[name], { name, hint, unit: shownAs });
  };
  const ctl = {
    ...numbers,
    // the chosen network's own default event, as its description gives it
    event: select({ name: 'event', id: 'run-event' }, eventOpts, network.default_event),
    controller: select({ name: 'controller', id: 'run-controller' }, controllerOptions(), parameter('controller').default),
    outflow_limit: select({ name: 'outflow_limit', id: 'run-outflow-limit' }, vocab.outflow_limits.map((o) => ({ value: o.name, label: o.label })), parameter('outflow_limit').default),
    forecast_id: select({ name: 'forecast_id', id: 'run-forecast' }, [{ value: '', label: 'synthetic (from p, a, b)' }, ...forecasts.map((f) => ({ value: f.id, label: `#${f.id} ${f.name || ''} · ${dateTime(f.reference_time)}` }))], ''),
    family: select({ name: 'family', id: 'sweep-family' }, vocab.families.map((f) => ({ value: f.name, label: `${f.name}: ${f.label} (${num(f.runs)} runs)` })), vocab.families[0].name),
    name: h('input', { type: 'text', name: 'name', id: 'sweep-name', maxlength: 255, placeholder: 'default: <family> on <event>' }),
  };
  const runOnly = h(
    'div',
    { class: 'grid-4', id: 'run-fields' },
    field('Controller', ctl.controller, { name: 'controller' }),
    ...Object.keys(NUMBERS).filter((name) => name !== 'horizon').map(numberField),
    field('Forecast', ctl.forecast_id, { name: 'forecast_id', hint: `${labelsOf('uses_forecast')} steer by it` }),
  );
  const sweepOnly = h('div', { class: 'grid-4', id: 'sweep-fields', hidden: true }, field('Family', ctl.family, { name: 'family' }), field('Name', ctl.name, { name: 'name' }));
  const submit = h('button', { type: 'submit', class: 'btn primary', id: 'launch-submit' }, 'Launch run');
  const message = h('div', { class: 'form-message', id: 'launch-message', 'aria-live': 'polite' });
  const form = h(
    'form',
    { class: 'form', id: 'launch-form', novalidate: true },
    h('fieldset', { class: 'inline' }, h('legend', {}, 'Launch'), h('label', { for: 'launch-run' }, kindRun, ' a run'), h('label', { for: 'launch-sweep' }, kindSweep, ' a sweep (a paper family)')),
    h('div', { class: 'grid-4' }, field('Event', ctl.event, { name: 'event' }), numberField('horizon'), field('Outflow limit', ctl.outflow_limit, { name: 'outflow_limit' })),
    runOnly,
    sweepOnly,
    h('div', { class: 'actions' }, submit),
    message,
  );
  const toggle = () => {
    runOnly.hidden = kindSweep.checked;
    sweepOnly.hidden = !kindSweep.checked;
    submit.textContent = kindSweep.checked ? 'Launch sweep' : 'Launch run';
  };
  kindRun.addEventListener('change', toggle);
  kindSweep.addEventListener('change', toggle);
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearFieldErrors(form);
    message.replaceChildren();
    const sweep = kindSweep.checked;
    const common = { event: ctl.event.value, horizon: Number(ctl.horizon.value), outflow_limit: ctl.outflow_limit.value };
    let body;
    if (sweep) {
      body = { ...common, family: ctl.family.value };
      if (ctl.name.value.trim()) body.name = ctl.name.value.trim();
    } else {
      body = {
        ...common,
        controller: ctl.controller.value,
        gamma: Number(ctl.gamma.value),
        bound: Number(ctl.bound.value),
        scale: Number(ctl.scale.value),
        offset: toSI(Number(ctl.offset.value), 'flow'), // typed in the display unit (units.js)
      };
      if (ctl.seed.value !== '') body.seed = Number(ctl.seed.value);
      if (ctl.forecast_id.value) body.forecast_id = Number(ctl.forecast_id.value);
    }
    submit.disabled = true;
    try {
      const out = sweep ? await api.createSweep(body) : await api.createRun(body);
      if (!ctx.alive()) return;
      message.append(
        h('p', { class: 'alert alert-ok', dataset: sweep ? { sweep: out.id } : { run: out.id } }, h('strong', {}, 'Queued: '),
          sweep ? `sweep #${out.id} (${num(out.members.length)} runs). ` : `run #${out.id}. `,
          sweep ? h('a', { href: `#/compare?sweep=${out.id}` }, 'its tables') : h('a', { href: `#/runs/${out.id}` }, 'its detail'),
          ' (the progress is in the list below).'),
      );
      await onQueued(out);
    } catch (exc) {
      if (!ctx.alive()) return;
      const rest = exc instanceof ApiError ? showFieldErrors(form, exc.problems) : [];
      if (!(exc instanceof ApiError) || exc.status !== 422 || rest.length) message.append(errorBox(exc));
    } finally {
      submit.disabled = false;
    }
  });
  return section('Launch a run or a sweep', form);
}
