// Plotly, loaded on demand: the first chart of a page asks for it, pages without charts never
// load its ~4.8 MB. loadPlotly() adds one <script src="/static/vendor/plotly.min.js"> (same
// origin, so the Content-Security-Policy allows it) and resolves with window.Plotly; every later
// call shares that one promise. A failed load can be tried again.

const SRC = '/static/vendor/plotly.min.js';
const TIMEOUT_MS = 30000;
let pending = null;

/** true once Plotly has run (no request is started by asking). */
export function plotlyLoaded() {
  return Boolean(window.Plotly);
}

/** Promise<Plotly>: loads plotly.min.js the first time it is called. */
export function loadPlotly() {
  if (window.Plotly) return Promise.resolve(window.Plotly);
  if (!pending) {
    pending = new Promise((resolve, reject) => {
      const script = document.createElement('script');
      script.src = SRC;
      script.async = true;
      script.dataset.plotly = 'lazy';
      const timer = setTimeout(() => reject(new Error('Plotly did not load in time')), TIMEOUT_MS);
      script.addEventListener('load', () => {
        clearTimeout(timer);
        if (window.Plotly) resolve(window.Plotly);
        else reject(new Error('plotly.min.js ran but defined no Plotly'));
      });
      script.addEventListener('error', () => {
        clearTimeout(timer);
        script.remove();
        reject(new Error(`Plotly could not be loaded from ${SRC}`));
      });
      document.head.append(script);
    }).catch((exc) => {
      pending = null;
      throw exc;
    });
  }
  return pending;
}
