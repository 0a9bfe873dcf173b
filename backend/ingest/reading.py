"""What an ingestion source may read, and how: a drop folder's regular files inside it (never
a link or a path out of it) and an HTTP(S) answer fetched with httpx within the source's limits
(redirects, hosts, public addresses, size, time), with the source's secrets kept out of every
message and log line. :mod:`backend.ingest` schedules the passes and stores what they read.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import os
import socket
import stat
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import httpx

from backend.config import IngestSource
from backend.config.transport import not_public, redact_url


class Skipped(Exception):
    """A folder's entry that is not read; the message says why."""


LINK = "a symbolic link (links are not followed)"


def refuse_outside(root: Path, path: Path, st: os.stat_result) -> None:
    """Skipped unless ``path`` (its ``lstat``: ``st``) is a regular file inside ``root``."""
    if stat.S_ISLNK(st.st_mode):
        raise Skipped(LINK)
    if not stat.S_ISREG(st.st_mode):
        raise Skipped("not a regular file")
    try:
        real = path.resolve(strict=True)
    except (OSError, RuntimeError):
        raise Skipped("its path cannot be resolved") from None
    if not real.is_relative_to(root):
        raise Skipped("its path leads outside the folder (through a linked directory)")


def read_regular(path: Path, st: os.stat_result, limit: int) -> bytes:
    """At most ``limit + 1`` bytes of the regular file ``path``, opened without following a
    link and only if it is still the file ``st`` describes."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise Skipped(LINK) from None
        raise
    with open(fd, "rb") as f:
        now = os.fstat(f.fileno())
        if not stat.S_ISREG(now.st_mode) or (now.st_dev, now.st_ino) != (st.st_dev, st.st_ino):
            raise Skipped("it was replaced while being opened")
        return f.read(limit + 1)


# --- a URL ------------------------------------------------------------------------------------

USER_AGENT = "ccmpc-ingest/0.1"
MAX_REDIRECTS = 5  # with redirects = "same-origin"
_PORTS = {"http": 80, "https": 443}


class FetchError(Exception):
    """The URL could not be fetched; the message is safe to store and show (no secret)."""


class TooLarge(FetchError):
    """The answer is larger than the limit (it was cut there)."""


@dataclass(frozen=True)
class Fetched:
    data: bytes
    media_type: str
    url: httpx.URL  # where the answer came from (after the redirects followed)


#: host, port -> the addresses to connect to (``socket.getaddrinfo`` in :func:`resolve`)
Resolver = Callable[[str, int], list[str]]


def resolve(host: str, port: int) -> list[str]:
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    return list(dict.fromkeys(str(info[4][0]) for info in infos))


def scrub(text: str, secrets: Iterable[str]) -> str:
    """``text`` with every secret replaced by ``***``."""
    for secret in secrets:
        text = text.replace(secret, "***")
    return text


def fetch(src: IngestSource, limit: int, resolver: Resolver = resolve) -> Fetched:
    """GET the source's url as its settings allow (redirects, hosts, addresses, credentials);
    at most ``limit`` bytes (:class:`TooLarge` past it), all within ``src.timeout_s``.

    Raises :class:`FetchError` with a message that names the reason and no secret."""
    deadline = time.monotonic() + src.timeout_s
    url = httpx.URL(str(src.url))
    if src.query:
        url = url.copy_merge_params(src.query)
    headers = {"User-Agent": USER_AGENT, "Accept-Encoding": "identity", **src.headers}
    auth = httpx.BasicAuth(*src.basic_auth) if src.basic_auth is not None else None
    secrets = src.secrets()
    _keep_out_of_logs(secrets)
    try:
        with httpx.Client(trust_env=False, follow_redirects=False) as client:
            for _ in range(MAX_REDIRECTS + 1):
                if not src.host_allowed(url.host):
                    raise FetchError(f"{url.host} is not in allowed_hosts {src.allowed_hosts}")
                resp = _send(client, src, url, headers, auth, deadline, resolver)
                try:
                    if resp.is_redirect:
                        url = _redirect(src, url, resp)
                        continue
                    if not resp.is_success:
                        raise FetchError(f"HTTP {resp.status_code} {resp.reason_phrase}")
                    data = _read(resp, limit, deadline, src.timeout_s)
                    ctype = resp.headers.get("Content-Type", "")
                    return Fetched(data, ctype.split(";")[0].strip(), url)
                finally:
                    resp.close()
    except FetchError as exc:
        raise type(exc)(scrub(str(exc), secrets)) from None
    except (httpx.HTTPError, httpx.InvalidURL, OSError, ValueError) as exc:
        reason = scrub(f"{type(exc).__name__}: {exc}", secrets)
        raise FetchError(redact_url(reason) if "://" in reason else reason) from None
    raise FetchError(f"more than {MAX_REDIRECTS} redirects")


def _port(url: httpx.URL) -> int:
    return url.port or _PORTS[url.scheme]


def _origin(url: httpx.URL) -> tuple[str, str, int]:
    return url.scheme, url.host.lower(), _port(url)


def _timed_out(timeout_s: float) -> FetchError:
    return FetchError(f"timed out: not done within timeout_s = {timeout_s:g} s")


def _addresses(src: IngestSource, url: httpx.URL, resolver: Resolver) -> list[str | None]:
    """The addresses to connect to: each checked (None: the host as it is, allow_private)."""
    host = url.host
    if src.allow_private:
        return [None]
    try:
        literal = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        literal = None
    if literal is not None:
        reason = not_public(literal)
        if reason is not None:
            raise FetchError(
                f"{host} is {reason}: refused (a source with allow_private = true may fetch "
                "from it)"
            )
        return [None]
    try:
        found = resolver(host, _port(url))
    except (OSError, UnicodeError) as exc:
        raise FetchError(
            f"cannot resolve {host}: {getattr(exc, 'strerror', None) or exc}"
        ) from None
    if not found:
        raise FetchError(f"cannot resolve {host}: no address")
    for addr in found:
        reason = not_public(ipaddress.ip_address(addr.split("%", 1)[0]))
        if reason is not None:
            raise FetchError(
                f"{host} resolves to {addr}, {reason}: refused (a source with allow_private = "
                "true may fetch from it)"
            )
    return list(found)


def _send(
    client: httpx.Client,
    src: IngestSource,
    url: httpx.URL,
    headers: dict[str, str],
    auth: httpx.Auth | None,
    deadline: float,
    resolver: Resolver,
) -> httpx.Response:
    """One GET of ``url``, connected to an address that was checked (not looked up again)."""
    failed: Exception | None = None
    for addr in _addresses(src, url, resolver):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise _timed_out(src.timeout_s)
        target, extra, ext = url, {}, {}
        if addr is not None:  # the checked address, the name for Host, SNI and the certificate
            target = url.copy_with(host=addr)
            extra = {"Host": url.netloc.decode("ascii")}
            if url.scheme == "https":
                ext = {"sni_hostname": url.host}
        req = client.build_request(
            "GET", target, headers={**headers, **extra}, extensions=ext, timeout=remaining
        )
        try:
            return client.send(req, auth=auth, stream=True)
        except httpx.ConnectError as exc:
            failed = exc  # the next address
        except httpx.TimeoutException:
            raise _timed_out(src.timeout_s) from None
    raise FetchError(f"cannot connect to {url.host}:{_port(url)}: {failed}")


def _redirect(src: IngestSource, url: httpx.URL, resp: httpx.Response) -> httpx.URL:
    """Where a redirect leads, if the source allows it; FetchError naming why not."""
    code = resp.status_code
    try:
        target = url.join(resp.headers["Location"])
    except (httpx.InvalidURL, ValueError):
        raise FetchError(f"HTTP {code}: a redirect to a URL that cannot be parsed") from None
    shown = redact_url(str(target))
    if target.scheme not in _PORTS:
        raise FetchError(f"HTTP {code}: a redirect to {shown} refused: only http and https")
    if src.redirects == "none":
        raise FetchError(
            f"HTTP {code}: a redirect to {shown} refused: this source follows none "
            '(redirects = "none")'
        )
    if _origin(target) != _origin(url):
        raise FetchError(
            f"HTTP {code}: a redirect to {shown} refused: another origin than "
            f'{url.scheme}://{url.netloc.decode("ascii")} (redirects = "same-origin")'
        )
    return target.copy_merge_params(src.query) if src.query else target


def _read(resp: httpx.Response, limit: int, deadline: float, timeout_s: float) -> bytes:
    declared = resp.headers.get("Content-Length", "")
    if declared.isdigit() and int(declared) > limit:
        raise TooLarge(
            f"the answer is {int(declared):,} bytes, larger than the limit of {limit:,} bytes "
            "(not read)"
        )
    buf = bytearray()
    try:
        for chunk in resp.iter_bytes():
            buf += chunk
            if len(buf) > limit:
                raise TooLarge(
                    f"the answer is larger than the limit of {limit:,} bytes (cut there)"
                )
            if time.monotonic() > deadline:
                raise _timed_out(timeout_s)
    except httpx.TimeoutException:
        raise _timed_out(timeout_s) from None
    except httpx.HTTPError as exc:
        raise FetchError(f"the answer broke off: {type(exc).__name__}") from None
    return bytes(buf)


#: the secrets of every source fetched so far: never in what httpx and httpcore log
_log_secrets: tuple[str, ...] = ()
_log_lock = threading.Lock()
#: the loggers of httpx (every request's URL, at INFO) and httpcore (headers, at DEBUG)
HTTP_LOGGERS = (
    "httpx",
    "httpcore.connection",
    "httpcore.http11",
    "httpcore.http2",
    "httpcore.proxy",
    "httpcore.socks",
)


def _keep_out_of_logs(secrets: Iterable[str]) -> None:
    global _log_secrets
    new = set(secrets) - set(_log_secrets)
    if new:
        with _log_lock:
            _log_secrets = tuple(sorted({*_log_secrets, *new}, key=len, reverse=True))


class _Redacted(logging.Filter):
    """What httpx and httpcore log: URLs without their user info and query values, and no
    secret of an ingest source."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args
        if isinstance(args, tuple) and any(isinstance(a, httpx.URL) for a in args):
            record.args = tuple(redact_url(str(a)) if isinstance(a, httpx.URL) else a for a in args)
        secrets = _log_secrets
        if secrets:
            message = record.getMessage()
            clean = scrub(message, secrets)
            if clean != message:
                record.msg, record.args = clean, ()
        return True


def _redact_http_logs() -> None:
    for name in HTTP_LOGGERS:
        logger = logging.getLogger(name)
        if not any(type(f).__name__ == _Redacted.__name__ for f in logger.filters):
            logger.addFilter(_Redacted())


_redact_http_logs()
