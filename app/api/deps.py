"""Request context: the app's parts, and who is asking."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request

from app.jobs import JobsBusy
from app.twin import Twin


def get_twin(request: Request) -> Twin:
    twin: Twin = request.app.state.twin
    return twin


def client_id(
    request: Request,
    x_fintwin_client: Annotated[
        str | None, Header(max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$", description="your client id (hello.client_id)")
    ] = None,
    x_fintwin_secret: Annotated[
        str | None, Header(max_length=128, description="its secret (hello.client_secret)")
    ] = None,
) -> str | None:
    """Who is asking, proven (``app.identity``): the id of X-Fintwin-Client if X-Fintwin-Secret
    is its secret (403 otherwise); None for a client that names nobody."""
    if not x_fintwin_client:
        return None
    if not request.app.state.views.identities.proves(x_fintwin_client, x_fintwin_secret):
        raise HTTPException(
            403,
            detail={
                "msg": f"X-Fintwin-Client {x_fintwin_client!r} needs its own "
                "X-Fintwin-Secret (the client_secret of your websocket's hello, "
                "or of POST /api/clients)"
            },
        )
    return x_fintwin_client


def same_client(named: str, client: str | None) -> str:
    """A request that names a client (``client_id`` in its body or query) may name only the
    client it proved to be: 403 otherwise."""
    if client != named:
        raise HTTPException(
            403,
            detail={
                "msg": f"this request names client {named!r}: prove it is you with "
                "X-Fintwin-Client and X-Fintwin-Secret (you may act only as yourself)"
            },
        )
    return named


def client_if_proven(
    request: Request,
    x_fintwin_client: Annotated[str | None, Header(max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")] = None,
    x_fintwin_secret: Annotated[str | None, Header(max_length=128)] = None,
) -> str | None:
    """For STOP, which anyone may send and which is never refused: the proven id, or None."""
    if x_fintwin_client and request.app.state.views.identities.proves(x_fintwin_client, x_fintwin_secret):
        return x_fintwin_client
    return None


TwinDep = Annotated[Twin, Depends(get_twin)]
ClientDep = Annotated[str | None, Depends(client_id)]
AnyoneDep = Annotated[str | None, Depends(client_if_proven)]


def job_owner(request: Request, client: ClientDep) -> str:
    """Whose job a request starts (``app.jobs``: each owner gets a fair share of the workers):
    the proven client id, or for an anonymous request the peer's address. (The server's own
    live refit is ``"server"``.)"""
    if client:
        return f"client:{client}"
    return f"peer:{request.client.host if request.client else 'unknown'}"


OwnerDep = Annotated[str, Depends(job_owner)]


def too_busy(exc: JobsBusy) -> HTTPException:
    """429 with Retry-After (whole seconds): the owner's own job runs, or every worker is busy."""
    return HTTPException(
        429,
        detail={"msg": str(exc), "reason": exc.reason, "retry_after_s": exc.retry_after},
        headers={"Retry-After": str(exc.retry_after)},
    )
