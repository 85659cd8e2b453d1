"""Headless Chromium (Debian's: no browser download) driven by Playwright."""

from __future__ import annotations

import os

import httpx
import pytest

from app.testing import CHROMIUM, launch, wait_for

__all__ = ["CHROMIUM", "VIEWPORT", "Tab", "launch", "needs_chromium"]

VIEWPORT = {"width": 1280, "height": 720}
playwright_api = pytest.importorskip("playwright.sync_api")

# In CI (CI=true) a missing browser is a failure, not a skip: .ci/run installs it.
needs_chromium = pytest.mark.skipif(
    not os.path.exists(CHROMIUM) and os.environ.get("CI") != "true",
    reason="Debian chromium is not installed (apt-get install -y chromium; .ci/run installs it)",
)


class Tab:
    """One dashboard in its own browser context (its own sessionStorage and localStorage)."""

    def __init__(
        self,
        browser,
        server,
        viewport=None,
        with_3d: bool = False,
        name: str | None = None,
        color_scheme: str | None = None,
    ):
        self.context = browser.new_context(viewport=viewport or VIEWPORT, color_scheme=color_scheme)
        self.logs: list[str] = []
        self.errors: list[str] = []
        if not with_3d and server.view3d_url:
            self.context.route(
                server.view3d_url + "/**",
                lambda route: route.fulfill(
                    status=200, content_type="text/html", body="<!doctype html><title>3D view stand-in</title>"
                ),
            )
        self.page = self.context.new_page()
        self.page.set_default_navigation_timeout(120000)  # a deadline: a machine whose cores are busy loads slowly
        self.page.on("console", lambda m: self.logs.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.answers: list[str] = []  # the API's answers, for a failure's message
        self.page.on("response", self._answer)
        if name:
            self.page.add_init_script(f"localStorage.setItem('fintwin-name', {name!r})")
        self.page.goto(server.url + "/dashboard/")
        self.wait("() => window.fintwinStats && fintwinStats.hello !== null && fintwinStats.samples > 20")

    def _answer(self, r) -> None:
        if "/api/" in r.url:
            self.answers.append(f"{r.request.method} {r.url.split('/api/')[-1]} {r.status}")

    def wait(self, fn: str, timeout_s: float = 15, arg=None):
        assert fn.lstrip().startswith("(") or fn.lstrip().startswith("function"), "pass a function (CSP: no eval)"
        try:
            return self.page.wait_for_function(fn, arg=arg, timeout=timeout_s * 1000)
        except playwright_api.TimeoutError:
            state = self.page.evaluate("""() => Object.fromEntries(['control', 'banner', 'gait-msg', 'link-pill']
                .map(id => [id, document.getElementById(id).textContent]))""")
            raise AssertionError(
                f"timed out after {timeout_s} s waiting for {fn}\npage: {state}\n"
                f"errors: {self.errors}\nconsole: {self.logs[-10:]}\n"
                f"api: {self.answers[-12:]}"
            ) from None

    def js(self, fn: str, arg=None):
        return self.page.evaluate(fn, arg)

    def shows(self, selector: str, text: str, timeout_s: float = 15):
        """Wait until some element matching ``selector`` contains ``text``."""
        return self.wait(
            "([s, t]) => [...document.querySelectorAll(s)].some(n => n.textContent.includes(t))",
            timeout_s,
            [selector, text],
        )

    def box(self, selector: str) -> list[float]:
        return self.js(
            "(s) => { const b = document.querySelector(s).getBoundingClientRect(); "
            "return [b.left, b.top, b.right, b.bottom]; }",
            selector,
        )

    @property
    def client_id(self) -> str:
        return self.js("() => fintwinStats.hello.client_id")

    @property
    def proof(self) -> dict[str, str]:
        """The headers that act as this tab (its id and the secret its hello gave it)."""
        return self.js(
            "() => ({'X-Fintwin-Client': fintwinStats.hello.client_id, "
            "'X-Fintwin-Secret': fintwinStats.hello.client_secret})"
        )

    def csp_violations(self) -> list[str]:
        return [m for m in self.logs if "Refused to" in m or "Content Security Policy" in m]

    def close(self):
        """Close the tab as a user does: the page says ``bye`` (its pagehide handler) and its control
        is free at once, not after the 30 s a lost connection keeps it (issue 23). Playwright's
        context.close() on a page busy with the 3D view does not always run pagehide before the
        renderer goes, so the handler is run here and the server's answer awaited."""
        try:
            me = self.js("() => fintwinStats.hello && fintwinStats.hello.client_id")
            self.js("() => dispatchEvent(new PageTransitionEvent('pagehide'))")
            url = self.page.url.split("/dashboard/")[0]

            def released() -> bool:
                holder = httpx.get(url + "/api/control", timeout=10).json()["holder"]
                return not holder or holder["client_id"] != me

            if me:
                wait_for(released, 10, what="the closed tab's control to be free", interval=0.05)
        except (playwright_api.Error, httpx.HTTPError, AssertionError):
            pass  # the page or the server is gone already
        self.context.close()
