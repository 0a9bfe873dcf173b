"""What the sections that connect somewhere share: ingest sources (``url``), webhook and e-mail
targets.

- :func:`redact_url`: a URL as it may be stored or shown (its user info and every query value
  replaced by ``***``, no fragment);
- :func:`is_loopback`: a host that never leaves the machine (``localhost``, 127.0.0.0/8, ::1);
- :func:`not_public`: why an address is not one a feed may be fetched from (loopback, private,
  link-local, ...), or None;
- :func:`plain_text_credentials`: credentials over plain text are refused when the settings are
  loaded, unless the host is loopback or the section says ``allow_insecure = true`` (then a
  warning is logged).
"""

from __future__ import annotations

import ipaddress
import logging
from urllib.parse import urlsplit, urlunsplit

log = logging.getLogger("ccmpc.config")

REDACTED = "***"
_NAT64 = ipaddress.ip_network("64:ff9b::/96")


def redact_url(url: str) -> str:
    """``url`` with its user info and query values replaced by ``***`` and no fragment; text
    that is not a URL with a host (a folder's path) is returned as it is."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        return "<a URL that cannot be parsed>"
    if not parts.scheme or not parts.netloc:
        return url
    host = parts.hostname or ""
    netloc = f"[{host}]" if ":" in host else host
    if port is not None:
        netloc += f":{port}"
    if "@" in parts.netloc:
        netloc = f"{REDACTED}@{netloc}"
    query = "&".join(
        f"{piece.split('=', 1)[0]}={REDACTED}" if "=" in piece else REDACTED
        for piece in parts.query.split("&")
        if piece
    )
    return urlunsplit((parts.scheme, netloc, parts.path, query, ""))


def _address(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(host.strip().strip("[]").split("%", 1)[0])
    except ValueError:
        return None


def is_loopback(host: str) -> bool:
    """``localhost`` or a loopback address (also IPv4-mapped); a name is not resolved."""
    if host.strip().rstrip(".").lower() == "localhost":
        return True
    ip = _address(host)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip is not None and ip.is_loopback


def not_public(ip: ipaddress.IPv4Address | ipaddress.IPv6Address) -> str | None:
    """Why ``ip`` is not a public unicast address (None: it is one). An IPv4 address inside an
    IPv6 one (mapped, NAT64, 6to4, Teredo) is judged as that IPv4 address."""
    if isinstance(ip, ipaddress.IPv6Address):
        inner = ip.ipv4_mapped or ip.sixtofour
        if inner is None and ip in _NAT64:
            inner = ipaddress.IPv4Address(int(ip) & 0xFFFFFFFF)
        if inner is None and ip.teredo is not None:
            inner = ip.teredo[1]
        if inner is not None:
            return not_public(inner)
    if ip.is_loopback:
        return "a loopback address"
    if ip.is_link_local:
        return "a link-local address"
    if ip.is_multicast:
        return "a multicast address"
    if ip.is_unspecified:
        return "the unspecified address"
    if ip.is_private:
        return "a private address"
    if not ip.is_global:
        return "not a public address"
    return None


def plain_text_credentials(what: str, host: str, allow_insecure: bool) -> None:
    """Credentials are about to be sent to ``host`` without TLS: ValueError unless ``host`` is
    loopback or ``allow_insecure`` (then a warning in the log)."""
    if is_loopback(host):
        return
    if not allow_insecure:
        raise ValueError(
            f"{what}: credentials would go to {host} without TLS; use TLS (https, starttls or "
            "ssl), a loopback host, or set allow_insecure = true"
        )
    log.warning(
        "%s: credentials go to %s without TLS (allow_insecure = true); anyone on the path can "
        "read them",
        what,
        host,
    )
