"""Request context: the twin, the caller's client id, and the token check."""

from __future__ import annotations

import hmac

from fastapi import Depends, Header, HTTPException, Query, Request, WebSocket

from app.twin import Twin


def get_twin(request: Request) -> Twin:
    return request.app.state.twin


def token_ok(expected: str | None, given: str | None) -> bool:
    if not expected:
        return True
    return given is not None and hmac.compare_digest(given.encode(), expected.encode())


def _bearer(authorization: str | None) -> str | None:
    if authorization and authorization.lower().startswith("bearer "):
        return authorization[7:].strip()
    return None


def require_token(request: Request, authorization: str | None = Header(None),
                  x_fintwin_token: str | None = Header(None), token: str | None = Query(None)) -> None:
    """With a token configured (always when bound beyond loopback), every API call carries it:
    ``Authorization: Bearer <token>``, ``X-Fintwin-Token`` or ``?token=``."""
    expected = request.app.state.settings.token
    given = _bearer(authorization) or x_fintwin_token or token
    if not token_ok(expected, given):
        raise HTTPException(401, detail={"msg": "a token is required: send Authorization: Bearer <token>"},
                            headers={"WWW-Authenticate": "Bearer"})


def client_id(x_fintwin_client: str | None = Header(None, max_length=64)) -> str | None:
    """Who is asking (the dashboard sends a random id per tab); None for a plain script."""
    return x_fintwin_client or None


def websocket_token_ok(ws: WebSocket) -> bool:
    expected = ws.app.state.settings.token
    given = ws.query_params.get("token") or _bearer(ws.headers.get("authorization"))
    return token_ok(expected, given)


Authorized = Depends(require_token)
