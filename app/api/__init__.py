"""The HTTP and websocket boundary: FastAPI routers; pydantic models live only here."""
