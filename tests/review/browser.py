"""Drive the review page in headless Chromium (Debian's /usr/bin/chromium through Playwright), for the review
tests and the end-to-end chain test: start a server in a thread, accept predicted fruits by clicking.

    with review_server(dataset_dir, predictions="preds.json") as url:
        ann_ids = accept_predictions_in_browser(url, 2)
"""
from __future__ import annotations

import contextlib
import re
import socket
import threading
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
READY = "body[data-state=ready]"
SAVED = "document.body.dataset.state === 'saved'"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def review_server(dataset, **create_app_kw):
    """``tomatovision review`` in a thread on a free port; yields its URL (``http://127.0.0.1:PORT``)."""
    from tomatovision.review.app import create_app, make_server

    port = free_port()
    srv = make_server(create_app(dataset, **{"labeller": "tester", **create_app_kw}), port)
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    t0 = time.monotonic()
    while not srv.started:
        if time.monotonic() - t0 > 20 or not th.is_alive():
            raise RuntimeError("review server did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        srv.should_exit = True
        th.join(10)


@contextlib.contextmanager
def browser_page(chromium: str = CHROMIUM, width: int = 1400, height: int = 950):
    """A Playwright page in headless Chromium; page errors are collected in ``page.errors``."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.errors = []
            page.on("pageerror", lambda e: page.errors.append(str(e)))
            yield page
        finally:
            browser.close()


def accept_current(page) -> int:
    """Click Accept on the first predicted fruit of the open frame (the best score shown); its new annotation id."""
    page.locator("#cands tbody tr").first.locator("button.accept").click()
    page.wait_for_function(SAVED + " && /is fruit annotation/.test(document.querySelector('#status').textContent)")
    m = re.search(r"is fruit annotation (\d+)", page.locator("#status").inner_text())
    return int(m.group(1))


def accept_predictions_in_browser(url: str, n: int, frame: int | None = None, screenshot: Path | None = None,
                                  chromium: str = CHROMIUM) -> list[int]:
    """Open the page (at ``#frame=<frame>`` if given), accept ``n`` predicted fruits by clicking their Accept
    buttons (moving to the next frame with ``]`` when a frame has none left); the new annotation ids."""
    out: list[int] = []
    with browser_page(chromium) as page:
        page.goto(url + "/" + (f"#frame={frame}" if frame is not None else ""))
        page.wait_for_selector(READY)
        n_frames = page.locator("#frames li").count()
        tried = 0
        while len(out) < n:
            if page.locator("#cands tbody tr").count() == 0:
                tried += 1
                if tried > n_frames:
                    raise AssertionError(f"only {len(out)} of {n} predictions could be accepted")
                page.keyboard.press("]")
                page.wait_for_function("document.body.dataset.state === 'ready'")
                continue
            out.append(accept_current(page))
        if screenshot is not None:
            page.screenshot(path=str(screenshot))
        if page.errors:
            raise AssertionError(f"page errors: {page.errors}")
    return out


__all__ = ["CHROMIUM", "accept_current", "accept_predictions_in_browser", "browser_page", "free_port",
           "review_server"]
