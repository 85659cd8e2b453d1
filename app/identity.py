"""Who a client is: a public id (a label others may see) and a secret only that client holds.

Every viewer gets both in its websocket's ``hello`` (``client_id``, ``client_secret``); a script
without a websocket gets them from ``POST /api/clients``. A state-changing request proves its
id with ``X-Fintwin-Client: <client_id>`` and ``X-Fintwin-Secret: <client_secret>``: control,
replay and jobs are bound to the id so proven, and a request that names another client's id
(in a header or a body) is 403. The ids are public (``GET /api/control`` shows the holder's),
the secrets never leave the connection that got them. Lives on the event loop, like the views.
"""

from __future__ import annotations

import hmac
import re
import secrets
from collections import OrderedDict

SCRIPT_CLIENTS = 256  # clients registered over HTTP kept at once (the oldest forgotten)
_PREFIX = re.compile(r"[^A-Za-z0-9_-]")


class Identities:
    def __init__(self) -> None:
        self._secrets: dict[str, str] = {}
        self._scripts: OrderedDict[str, None] = OrderedDict()

    def issue(self, prefix: str = "", taken: object = ()) -> tuple[str, str]:
        """A fresh (client_id, client_secret); ``prefix`` helps a person read the id."""
        stem = _PREFIX.sub("", prefix)[:24] or "viewer"
        client_id = f"{stem}-{secrets.token_hex(3)}"
        while client_id in self._secrets or client_id in taken:  # type: ignore[operator]
            client_id = f"{stem}-{secrets.token_hex(3)}"
        secret = secrets.token_urlsafe(24)
        self._secrets[client_id] = secret
        return client_id, secret

    def register_script(self, label: str = "") -> tuple[str, str]:
        """An identity for a client without a websocket (curl, a notebook)."""
        client_id, secret = self.issue(label or "script")
        self._scripts[client_id] = None
        while len(self._scripts) > SCRIPT_CLIENTS:
            old, _ = self._scripts.popitem(last=False)
            self._secrets.pop(old, None)
        return client_id, secret

    def forget(self, client_id: str) -> None:
        self._secrets.pop(client_id, None)
        self._scripts.pop(client_id, None)

    def proves(self, client_id: str, secret: str | None) -> bool:
        known = self._secrets.get(client_id)
        return known is not None and secret is not None and hmac.compare_digest(known.encode(), secret.encode())
