"""The operators' dashboard: ``/`` (index.html), its static files and Plotly's JavaScript.

Everything is served from disk with no network access: the pages from the ``frontend`` package
(beside ``backend`` in a source checkout and in site-packages alike), Plotly from the installed
``plotly`` Python package (``plotly/package_data/plotly.min.js``). The dashboard only talks to the
public REST API under ``/api/v1``; these routes need no token (they hold no data) and are left
out of the OpenAPI schema.

Headers:

- the HTML carries a Content-Security-Policy that allows only ``'self'`` (no inline scripts or
  styles, no frames, no other origins), ``X-Frame-Options: DENY``, ``nosniff`` and
  ``Referrer-Policy: no-referrer``;
- index.html is revalidated on every load (``no-cache`` with an ETag); it names the dashboard's
  own files by versioned URLs (``/static/js/app.js?v=<content hash>``), which are cached for a
  year as ``immutable``: a warm load asks for index.html and nothing else of the page. The
  modules import each other by their plain paths; an import map in index.html (allowed by its
  hash in the CSP, the page's only inline script) maps each one to its versioned URL, so an
  edited file has a new URL at the next load and nothing stale is run. A file asked for without
  its current version (an old page, a hand-typed URL) is served ``no-cache`` as before;
  Plotly is cached for a day, then revalidated;
- files of 1 KB or more go gzip-compressed to clients that accept it (plotly.min.js is ~4.8 MB,
  ~1.5 MB compressed); the compressed bytes are computed once per file version.

Plotly injects its base stylesheet with an inline ``<style>`` element, which the CSP refuses. The
same rules are served as ``/static/vendor/plotly.css`` (read out of plotly.min.js, so they match
the installed version), and index.html links them with the id and class Plotly looks for
(``plotly.js-style-global`` / ``no-inline-styles``), so Plotly skips its inline injection. Its
bundled map library adds one more ``<style>`` at load unless an element with a given id exists;
index.html's ``<!-- plotly-style-guards -->`` marker is replaced by such elements (ids read out
of plotly.min.js too), so the console stays free of CSP violations.

index.html's ``<!-- module-preloads -->`` marker becomes one ``<link rel="modulepreload">`` per
module under ``js/``: the browser asks for every module at once rather than one level of
imports after another; ``<!-- import-map -->`` becomes the import map.
"""

from __future__ import annotations

import ast
import base64
import functools
import gzip
import hashlib
import importlib.util
import json
import re
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response

router = APIRouter(include_in_schema=False)

#: Directories of the frontend package served under /static, and the file types served.
STATIC_DIRS = ("css", "js", "img")
MEDIA_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
}

CSP = "; ".join(
    [
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self'",
        "font-src 'self'",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    ]
)
HTML_HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Cross-Origin-Opener-Policy": "same-origin",
}
APP_CACHE = "no-cache"  # revalidate (ETag) on every load
#: a file asked for by its current versioned URL (?v=<its content hash>): it never changes
IMMUTABLE_CACHE = "public, max-age=31536000, immutable"
VENDOR_CACHE = "public, max-age=86400"
GZIP_MIN_BYTES = 1024
GUARD_MARKER = "<!-- plotly-style-guards -->"
#: replaced by a <link rel="modulepreload"> per module of js/: the browser asks for them all at
#: once instead of one level of imports after the other (issue 30: the Now page's first render)
MODULES_MARKER = "<!-- module-preloads -->"
IMPORT_MAP_MARKER = "<!-- import-map -->"
#: a dashboard file named in index.html's src/href attributes (versioned when the page is made)
_OWN_URL = re.compile(r'(src|href)="(/static/(?:js|css|img)/[^"?#]+)"')


def _frontend_dir() -> Path:
    """The ``frontend`` package directory: beside ``backend`` (checkout, editable or wheel
    install), else wherever ``import frontend`` would find it."""
    sibling = Path(__file__).resolve().parents[2] / "frontend"
    if (sibling / "index.html").is_file():
        return sibling
    spec = importlib.util.find_spec("frontend")
    if spec is not None and spec.submodule_search_locations:
        for loc in spec.submodule_search_locations:
            if (Path(loc) / "index.html").is_file():
                return Path(loc)
    return sibling  # missing: / answers 503 with a clear message


FRONTEND = _frontend_dir()


def _plotly_js() -> Path | None:
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    for loc in spec.submodule_search_locations:
        path = Path(loc) / "package_data" / "plotly.min.js"
        if path.is_file():
            return path
    return None


def _need_plotly() -> Path:
    path = _plotly_js()
    if path is None:
        raise HTTPException(
            503, detail="plotly is not installed (pip install 'plotly>=5'); the charts need it"
        )
    return path


def _version(path: Path) -> int:
    try:
        return path.stat().st_mtime_ns ^ path.stat().st_size
    except OSError as exc:
        raise HTTPException(404, detail="not found") from exc


# --- what is served, cached per file version ----------------------------------------------------


@functools.lru_cache(maxsize=64)
def _prepared(data: bytes) -> tuple[str, bytes | None]:
    """The ETag and the gzip bytes (None below GZIP_MIN_BYTES) of one file version."""
    etag = '"' + hashlib.sha256(data).hexdigest()[:32] + '"'
    packed = gzip.compress(data, compresslevel=6, mtime=0) if len(data) >= GZIP_MIN_BYTES else None
    return etag, packed


@functools.lru_cache(maxsize=64)
def _read(path: str, version: int) -> bytes:
    return Path(path).read_bytes()


def plotly_css(js: str) -> str:
    """Plotly's base style rules, read out of plotly.min.js (the object literal whose first key
    is ``"X,X div"``; ``X`` stands for ``.js-plotly-plot .plotly``, ``Y`` for
    ``.plotly-notifier``, as in plotly.js's ``src/css/plotcss``). Empty if not found."""
    start = js.find('"X,X div"')
    end = js.find("};", start) if start >= 0 else -1
    if end < 0:
        return ""
    string = r"""("(?:[^"\\]|\\.)*"|'(?:[^'\\]|\\.)*')"""
    rules = []
    for m in re.finditer(string + r"\s*:\s*" + string, js[start:end]):
        try:
            selector, style = ast.literal_eval(m.group(1)), ast.literal_eval(m.group(2))
        except (ValueError, SyntaxError):
            continue
        full = re.sub(r"^,", " ,", selector)
        full = full.replace("X", ".js-plotly-plot .plotly").replace("Y", ".plotly-notifier")
        rules.append(f"{full}{{{style}}}")
    return "".join(f"{r}\n" for r in rules)


_GUARD = re.compile(
    r'getElementById\("([0-9a-f]{16,})"\)\)\{var \w+=document\.createElement\("style"\)'
)


def style_guards(js: str) -> list[str]:
    """Ids whose presence stops plotly.min.js from adding an inline ``<style>`` at load."""
    return list(dict.fromkeys(_GUARD.findall(js)))


@functools.lru_cache(maxsize=4)
def _plotly_text(path: str, version: int) -> str:
    return Path(path).read_text(encoding="utf-8", errors="replace")


def _modules() -> tuple[str, ...]:
    """The dashboard's JavaScript modules, as the URLs index.html preloads."""
    root = FRONTEND / "js"
    return tuple(
        "/static/" + p.relative_to(FRONTEND).as_posix()
        for p in sorted(root.rglob("*.js"))
        if all(_SAFE_PART.match(part) for part in p.relative_to(FRONTEND).parts)
    )


def _static_path(url_path: str) -> Path | None:
    """The file behind ``/static/<url_path>`` if it is one the dashboard serves, else None: only
    css/, js/ and img/ of the frontend package, only known file types, no hidden files, no
    ``..``."""
    parts = url_path.split("/")
    if (
        len(parts) < 2
        or parts[0] not in STATIC_DIRS
        or not all(_SAFE_PART.match(p) for p in parts)
        or Path(url_path).suffix.lower() not in MEDIA_TYPES
    ):
        return None
    full = (FRONTEND / Path(*parts)).resolve()
    if FRONTEND.resolve() not in full.parents or not full.is_file():
        return None
    return full


def _content_version(path: Path) -> str:
    """A file's version for its URL: the first 16 hex digits of its bytes' SHA-256."""
    return _prepared(_read(str(path), _version(path)))[0][1:17]


def _versioned(url: str) -> str:
    """``/static/js/app.js`` -> ``/static/js/app.js?v=<hash>`` (unchanged if not served)."""
    path = _static_path(url.removeprefix("/static/"))
    return f"{url}?v={_content_version(path)}" if path is not None else url


def _import_map(modules: tuple[str, ...]) -> str:
    """The import map's JSON: each module's plain URL to its versioned one."""
    return json.dumps({"imports": {m: _versioned(m) for m in modules}}, separators=(",", ":"))


def _csp(import_map: str) -> str:
    """The page's CSP, with the import map allowed by its hash (it is an inline script)."""
    digest = base64.b64encode(hashlib.sha256(import_map.encode("utf-8")).digest()).decode()
    return CSP.replace("script-src 'self'", f"script-src 'self' 'sha256-{digest}'")


@functools.lru_cache(maxsize=8)
def _index_html(
    page: str,
    page_version: int,
    js: str | None,
    js_version: int,
    modules: tuple[str, ...] = (),
    import_map: str = "",
) -> bytes:
    html = Path(page).read_text(encoding="utf-8")
    guards = style_guards(_plotly_text(js, js_version)) if js else []
    tags = "\n  ".join(f'<meta name="plotly-style-guard" id="{g}">' for g in guards)
    preloads = "\n  ".join(f'<link rel="modulepreload" href="{m}">' for m in modules)
    html = html.replace(GUARD_MARKER, tags).replace(MODULES_MARKER, preloads)
    html = _OWN_URL.sub(lambda m: f'{m.group(1)}="{_versioned(m.group(2))}"', html)
    # the map goes in after the versioning, so its keys stay the plain URLs
    script = f'<script type="importmap">{import_map}</script>' if import_map else ""
    return html.replace(IMPORT_MAP_MARKER, script).encode("utf-8")


def _respond(
    request: Request,
    data: bytes,
    media_type: str,
    cache: str,
    extra: dict[str, str] | None = None,
) -> Response:
    """``data`` with an ETag (304 when it matches), gzip when accepted, and no body for HEAD."""
    etag, packed = _prepared(data)
    gzipped = packed is not None and bool(
        re.search(r"\bgzip\b", request.headers.get("accept-encoding", ""))
    )
    if gzipped:
        etag = etag[:-1] + '-gz"'  # each encoding its own validator
    headers = {"Cache-Control": cache, "ETag": etag, "X-Content-Type-Options": "nosniff"}
    headers.update(extra or {})
    if packed is not None:
        headers["Vary"] = "Accept-Encoding"
    if etag in [t.strip() for t in request.headers.get("if-none-match", "").split(",")]:
        return Response(status_code=304, headers=headers)
    if gzipped and packed is not None:
        headers["Content-Encoding"] = "gzip"
        data = packed
    if request.method == "HEAD":
        headers["Content-Length"] = str(len(data))
        return Response(content=b"", media_type=media_type, headers=headers)
    return Response(content=data, media_type=media_type, headers=headers)


# --- routes -------------------------------------------------------------------------------------


@router.api_route("/", methods=["GET", "HEAD"])
def index(request: Request) -> Response:
    """The dashboard (one page; its routes live in the URL's #fragment)."""
    page = FRONTEND / "index.html"
    if not page.is_file():
        raise HTTPException(503, detail=f"the dashboard files are not installed ({FRONTEND})")
    js = _plotly_js()
    modules = _modules()
    import_map = _import_map(modules)
    html = _index_html(
        str(page),
        _version(page),
        str(js) if js else None,
        _version(js) if js else 0,
        modules,
        import_map,
    )
    headers = {**HTML_HEADERS, "Content-Security-Policy": _csp(import_map)}
    return _respond(request, html, MEDIA_TYPES[".html"], APP_CACHE, headers)


@router.api_route("/static/vendor/plotly.min.js", methods=["GET", "HEAD"])
def plotly_script(request: Request) -> Response:
    path = _need_plotly()
    return _respond(request, _read(str(path), _version(path)), MEDIA_TYPES[".js"], VENDOR_CACHE)


@router.api_route("/static/vendor/plotly.css", methods=["GET", "HEAD"])
def plotly_stylesheet(request: Request) -> Response:
    path = _need_plotly()
    css = plotly_css(_plotly_text(str(path), _version(path))).encode("utf-8")
    return _respond(request, css, MEDIA_TYPES[".css"], VENDOR_CACHE)


_SAFE_PART = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")


@router.api_route("/static/{path:path}", methods=["GET", "HEAD"])
def static_file(path: str, request: Request) -> Response:
    """A file of the dashboard (see :func:`_static_path`); cached for a year when asked for by
    its current version (``?v=``), else revalidated on every use."""
    full = _static_path(path)
    if full is None:
        raise HTTPException(404, detail="not found")
    current = request.query_params.get("v") == _content_version(full)
    cache = IMMUTABLE_CACHE if current else APP_CACHE
    media = MEDIA_TYPES[full.suffix.lower()]
    return _respond(request, _read(str(full), _version(full)), media, cache)
