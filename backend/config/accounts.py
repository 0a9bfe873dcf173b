"""``[accounts]``: how long a person's session lasts and when an account locks (docs/api.md
"Accounts and tokens").

Example::

    [accounts]
    session_idle_s = 28800    # a session unused this long ends (8 h)
    session_max_s = 86400     # and any session ends this long after sign-in (24 h)
    lock_after = 5            # failed sign-ins in a row that lock the account
    lock_s = 900              # for this long (15 min)
    cookie_secure = "auto"    # Secure: "auto" (when the request came over https), true, false
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class AccountSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")

    session_idle_s: float = Field(8 * 3600.0, gt=0)
    session_max_s: float = Field(24 * 3600.0, gt=0)
    lock_after: int = Field(5, ge=1, le=1000)
    lock_s: float = Field(900.0, ge=0)
    # behind a TLS-terminating proxy the service sees http: set true there
    cookie_secure: bool | Literal["auto"] = "auto"
