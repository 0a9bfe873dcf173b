// The single-page app: hash routes, the navigation, the sign-in form, the token dialog and each
// page's lifetime.
//
//   #/now                     the situational picture, the newest plan and a form for a new one
//   #/forecasts[?id=N]        upload, list and plot forecasts
//   #/runs                    runs and sweeps, with live progress; launch a run or a sweep
//   #/runs/N[?start=s&end=s]  one run's traces in a window, its KPIs
//   #/compare?runs=1,2        the paper's tables and volume traces across runs (first = reference)
//   #/compare?sweep=N         the same for a sweep's families

import {
  api,
  askToken,
  currentNetwork,
  getToken,
  login,
  logout,
  onAuthNeeded,
  onTokenChange,
  setNetwork,
  setToken,
  SIGNED_IN,
  whoAmI,
} from './api.js';
import { h } from './dom.js';
import * as compare from './pages/compare.js';
import * as forecasts from './pages/forecasts.js';
import * as now from './pages/now.js';
import * as run from './pages/run.js';
import * as runs from './pages/runs.js';
import { errorBox } from './ui.js';
import { useNetwork } from './units.js';
import { loadVocabulary } from './vocabulary.js';

const ROUTES = [
  { re: /^\/?$/, page: now, nav: 'now' },
  { re: /^\/now$/, page: now, nav: 'now' },
  { re: /^\/forecasts$/, page: forecasts, nav: 'forecasts' },
  { re: /^\/runs$/, page: runs, nav: 'runs' },
  { re: /^\/runs\/(\d+)$/, page: run, nav: 'runs' },
  { re: /^\/compare$/, page: compare, nav: 'compare' },
];

/** What a page gets: its parameters, and timers and callbacks that end with the page. */
class PageContext {
  constructor(path, params, match) {
    this.path = path;
    this.params = params;
    this.match = match;
    this.live = true;
    this.cleanups = [];
  }

  alive() {
    return this.live;
  }

  onCleanup(fn) {
    this.cleanups.push(fn);
  }

  /** Run fn every ms (never overlapping) until the page is left or fn returns false. */
  every(ms, fn) {
    let timer = null;
    const tick = async () => {
      if (!this.live) return;
      let more = true;
      try {
        more = (await fn()) !== false;
      } catch (exc) {
        console.warn('poll failed', exc);
      }
      if (this.live && more) timer = setTimeout(tick, ms);
    };
    timer = setTimeout(tick, ms);
    this.onCleanup(() => clearTimeout(timer));
  }

  /** Change the query of the current route without rendering the page again. */
  setQuery(params) {
    const q = new URLSearchParams(params).toString();
    const hash = `#${this.path}${q ? `?${q}` : ''}`;
    if (hash !== window.location.hash) window.history.replaceState(null, '', hash);
  }

  destroy() {
    this.live = false;
    for (const fn of this.cleanups.splice(0)) {
      try {
        fn();
      } catch (exc) {
        console.warn(exc);
      }
    }
  }
}

let current = null;

function parseHash() {
  const raw = window.location.hash.replace(/^#/, '') || '/now';
  const [path, query = ''] = raw.split('?');
  return { path: path || '/now', params: new URLSearchParams(query) };
}

async function route() {
  const { path, params } = parseHash();
  const main = document.getElementById('main');
  if (current) current.destroy();
  let found = null;
  for (const r of ROUTES) {
    const m = r.re.exec(path);
    if (m) {
      found = { route: r, match: m };
      break;
    }
  }
  for (const a of document.querySelectorAll('nav a')) {
    a.classList.toggle('active', found !== null && a.dataset.page === found.route.nav);
    if (found !== null && a.dataset.page === found.route.nav) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  main.replaceChildren();
  if (!found) {
    main.append(h('section', { class: 'card' }, h('h1', {}, 'Not found'), h('p', {}, `No page at #${path}. `, h('a', { href: '#/now' }, 'Go to Now'))));
    return;
  }
  const ctx = new PageContext(path, params, found.match);
  current = ctx;
  pageTitle = found.route.page.title;
  showTitle();
  main.dataset.page = found.route.nav;
  try {
    await loadVocabulary(); // once: every page reads its names, labels and bounds from it
    if (!ctx.alive()) return;
    useNetwork(null); // SI until the page names the network it shows (units.js)
    await found.route.page.render(main, ctx);
  } catch (exc) {
    if (!ctx.alive()) return;
    console.error(exc);
    main.replaceChildren(errorBox(exc, { onRetry: route }));
  }
}

// --- the token dialog ------------------------------------------------------------------------

function tokenDialog(reason) {
  const dialog = document.getElementById('token-dialog');
  const input = document.getElementById('token-input');
  document.getElementById('token-reason').textContent = reason || '';
  input.value = '';
  return new Promise((resolve) => {
    const done = () => {
      dialog.removeEventListener('close', done);
      const value = dialog.returnValue === 'ok' ? input.value.trim() : '';
      input.value = '';
      resolve(value || null);
    };
    dialog.addEventListener('close', done);
    dialog.returnValue = '';
    if (!dialog.open) dialog.showModal();
    input.focus();
  });
}

// --- the sign-in form ---------------------------------------------------------------------------

/** Sign a person in: resolves SIGNED_IN (the session cookie is set), a token when "Use a
 *  token…" is chosen, or null when cancelled. A wrong password or a lock keeps the form open
 *  with the server's reason. */
function loginDialog(reason) {
  const dialog = document.getElementById('login-dialog');
  const form = document.getElementById('login-form');
  const name = document.getElementById('login-name');
  const password = document.getElementById('login-password');
  const error = document.getElementById('login-error');
  document.getElementById('login-reason').textContent = reason || '';
  error.hidden = true;
  password.value = '';
  return new Promise((resolve) => {
    const finish = (value) => {
      form.removeEventListener('submit', submit);
      document.getElementById('login-cancel').onclick = null;
      document.getElementById('login-token').onclick = null;
      password.value = '';
      if (dialog.open) dialog.close();
      resolve(value);
    };
    const submit = async (e) => {
      e.preventDefault();
      const ok = document.getElementById('login-ok');
      ok.disabled = true;
      try {
        await login(name.value.trim(), password.value);
        finish(SIGNED_IN);
      } catch (exc) {
        error.textContent = exc.message;
        error.hidden = false;
        password.value = '';
        password.focus();
      } finally {
        ok.disabled = false;
      }
    };
    form.addEventListener('submit', submit);
    document.getElementById('login-cancel').onclick = () => finish(null);
    document.getElementById('login-token').onclick = async () => {
      dialog.close();
      finish(await tokenDialog(reason));
    };
    dialog.oncancel = (e) => {
      e.preventDefault();
      finish(null);
    };
    if (!dialog.open) dialog.showModal();
    (name.value ? password : name).focus();
  });
}

/** The header: who is signed in (GET /auth/me) or which token this tab uses. */
async function showAuthState() {
  const token = getToken();
  const me = token ? null : await whoAmI();
  const person = me && me.kind === 'user';
  document.getElementById('auth-state').textContent = token
    ? `token …${token.slice(-4)} (this session)`
    : person
      ? `${me.name} (${me.role})`
      : 'not signed in';
  document.getElementById('auth-forget').hidden = !token;
  document.getElementById('auth-login').hidden = Boolean(token || person);
  document.getElementById('auth-logout').hidden = !person;
}

// --- the network selector --------------------------------------------------------------------

let pageTitle = '';

/** The dashboard's name, as the page's header writes it (index.html). */
const BRAND = (document.querySelector('.brand abbr') || {}).textContent || '';

/** "Now · theta · CC-MPC": the page and the network it shows (the header's choice, else the
 *  service's default once GET /networks has answered); the header names that network too. */
function showTitle() {
  const select = document.getElementById('network-select');
  const net = currentNetwork() || (select && select.value) || '';
  document.title = [pageTitle, net, BRAND].filter(Boolean).join(' · ');
  document.getElementById('brand-network').textContent = net;
}

/** Fill the header's network selector from GET /networks (shown when there are several);
 *  choosing one renders the page again on that network. */
async function showNetworks() {
  let list;
  try {
    list = await api.networks();
  } catch (exc) {
    return; // no token yet: asked again when one arrives
  }
  const select = document.getElementById('network-select');
  const fallback = (list.find((n) => n.default) || list[0] || {}).name || '';
  if (currentNetwork() && !list.some((n) => n.name === currentNetwork())) setNetwork('');
  select.replaceChildren(...list.map((n) => h('option', { value: n.name }, `${n.name} (${n.tanks.length} tanks)`)));
  select.value = currentNetwork() || fallback;
  document.getElementById('network-pick').hidden = list.length < 2;
  showTitle();
  select.onchange = () => {
    setNetwork(select.value === fallback ? '' : select.value);
    route();
  };
}

function init() {
  // a person signs in; a tab that was using a token is asked for another token
  onAuthNeeded((reason, { hadToken } = {}) => (hadToken ? tokenDialog(reason) : loginDialog(reason)));
  document.getElementById('token-cancel').addEventListener('click', () => {
    document.getElementById('token-dialog').close('cancel');
  });
  onTokenChange(() => {
    showAuthState();
    showNetworks();
  });
  showAuthState();
  document.getElementById('auth-change').addEventListener('click', async () => {
    const token = await tokenDialog('Enter the token to use for this session.');
    if (token) {
      setToken(token);
      route();
    }
  });
  document.getElementById('auth-login').addEventListener('click', async () => {
    const got = await askToken('Sign in with your account.');
    if (got) route();
  });
  document.getElementById('auth-logout').addEventListener('click', async () => {
    await logout();
    route();
  });
  document.getElementById('auth-forget').addEventListener('click', () => {
    setToken('');
    route();
  });
  window.addEventListener('hashchange', route);
  window.addEventListener('securitypolicyviolation', (e) => {
    console.error(`CSP violation: ${e.violatedDirective} ${e.blockedURI}`);
  });
  route();
  showNetworks();
}

init();
