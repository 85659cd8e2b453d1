"""Request context: the app's parts, and who is asking."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from app.twin import Twin


def get_twin(request: Request) -> Twin:
    return request.app.state.twin


def client_id(x_fintwin_client: Annotated[str | None, Header(max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$",
                                                             description="your client id (hello.client_id)")] = None
              ) -> str | None:
    """Who is asking (the dashboard sends its websocket's client id); None for a plain script."""
    return x_fintwin_client or None


TwinDep = Annotated[Twin, Depends(get_twin)]
ClientDep = Annotated[str | None, Depends(client_id)]
