"""E-mail delivery: one plain-text message per alarm change over SMTP.

``security``: "ssl" (SMTPS, usually port 465), "starttls" (port 587: plain, then TLS before
anything is sent) or "none" (a relay on the local host only). TLS verifies the server's
certificate against the system's CAs, or ``ca_file``; a login is made when ``username`` is set.
"""

from __future__ import annotations

import smtplib
import ssl
from email.message import EmailMessage
from email.utils import formatdate, make_msgid
from typing import Any

from backend.alarms.webhook import SendError
from backend.config.alarms import EmailTarget


def tls_context(target: EmailTarget) -> ssl.SSLContext:
    return ssl.create_default_context(
        cafile=str(target.ca_file) if target.ca_file is not None else None
    )


def compose(target: EmailTarget, delivery_id: int, payload: dict[str, Any]) -> EmailMessage:
    """The message: subject with severity, network and the alarm's message; the detail in
    the body as text (no links)."""
    alarm: dict[str, Any] = payload.get("alarm", {})
    change = str(payload.get("change", ""))
    severity = str(alarm.get("severity", "")).upper()
    network = alarm.get("network", "")
    prefix = {
        "raised": "",
        "acknowledged": "acknowledged: ",
        "escalated": "escalated: ",
        "updated": "updated: ",
        "cleared": "cleared: ",
    }
    subject = f"[ccmpc {severity}] {network}: {prefix.get(change, '')}{alarm.get('message', '')}"
    lines = [
        str(alarm.get("message", "")),
        "",
        f"alarm      {alarm.get('id')} ({alarm.get('key')})",
        f"state      {alarm.get('state')}",
        f"severity   {alarm.get('severity')}",
        f"network    {network}",
        f"raised     {alarm.get('raised_at')}",
    ]
    for label, key in (("acknowledged", "acknowledged_at"), ("cleared", "cleared_at")):
        if alarm.get(key):
            by = f" by {alarm['acknowledged_by']}" if key == "acknowledged_at" else ""
            lines.append(f"{label:<10} {alarm[key]}{by}")
    previous = payload.get("previous")
    if isinstance(previous, dict):
        was = ", ".join(f"{k} {v}" for k, v in previous.items())
        lines.append(f"{change:<10} {', '.join(payload.get('reasons', []))} (was: {was})")
        if payload.get("reopened"):
            lines.append("           the earlier acknowledgement no longer holds")
    detail = {k: v for k, v in (alarm.get("detail") or {}).items() if k != "history"}
    if detail:
        lines += ["", "detail:"] + [f"  {k}: {v}" for k, v in sorted(detail.items())]
    lines += ["", f"delivery {delivery_id} of ccmpc, target {target.name!r}"]
    msg = EmailMessage()
    msg["Subject"] = subject.replace("\n", " ")[:200]
    msg["From"] = target.sender
    msg["To"] = ", ".join(target.to)
    msg["Date"] = formatdate(usegmt=True)
    msg["Message-ID"] = make_msgid("ccmpc")
    msg["X-Ccmpc-Delivery"] = str(delivery_id)
    msg.set_content("\n".join(lines) + "\n")
    return msg


def send_email(target: EmailTarget, delivery_id: int, payload: dict[str, Any]) -> None:
    msg = compose(target, delivery_id, payload)
    try:
        smtp: smtplib.SMTP
        if target.security == "ssl":
            smtp = smtplib.SMTP_SSL(
                target.host, target.port, timeout=target.timeout_s, context=tls_context(target)
            )
        else:
            smtp = smtplib.SMTP(target.host, target.port, timeout=target.timeout_s)
        with smtp:
            smtp.ehlo()
            if target.security == "starttls":
                smtp.starttls(context=tls_context(target))
                smtp.ehlo()
            if target.username is not None:
                password = target.password.get_secret_value() if target.password else ""
                smtp.login(target.username, password)
            refused = smtp.send_message(msg)
        if refused:
            raise SendError(f"recipients refused: {sorted(refused)}")
    except (OSError, smtplib.SMTPException) as exc:
        raise SendError(f"{type(exc).__name__}: {exc}") from None
