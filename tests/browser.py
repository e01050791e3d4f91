"""A page opened in headless Chromium with the network off: what it loaded, fetched and logged.

Uses Playwright's Python API driving the system's Chromium (Debian's `chromium` package, which
the README's test command installs), so no browser is downloaded.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

# Software compositing and no /dev/shm: headless Chromium in a container, as CI runs it.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]
SCREENSHOT_TRIES = 3
IMAGES_LOADED = """() => Array.from(document.images).map(i => ({
    src: i.src.slice(0, 40), loaded: i.complete && i.naturalWidth > 0}))"""


@dataclass
class PageVisit:
    """What happened while a page loaded."""

    images: list[dict] = field(default_factory=list)
    fetched: list[str] = field(default_factory=list)  # requests other than the page and data: URIs
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)


def chromium_path() -> str:
    """The system Chromium, or an error saying how to install it."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise RuntimeError("no chromium on PATH: sudo apt-get install -y chromium (the README's "
                       "test command installs it)")  # fmt: skip


def visit_offline(page_file: Path, screenshot: Path) -> PageVisit:
    """Open `page_file` with the network off, wait for it to load, screenshot the whole page."""
    from playwright.sync_api import sync_playwright

    visit, url = PageVisit(), page_file.resolve().as_uri()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), headless=True,
                                    args=CHROMIUM_ARGS)  # fmt: skip
        try:
            context = browser.new_context(offline=True)
            page = context.new_page()
            page.on("request", lambda r: None if r.url in (url,) or r.url.startswith("data:")
                    else visit.fetched.append(r.url))  # fmt: skip
            page.on("console", lambda m: visit.console_errors.append(m.text)
                    if m.type == "error" else None)  # fmt: skip
            page.on("pageerror", lambda e: visit.page_errors.append(str(e)))
            page.goto(url, wait_until="load")
            visit.images = page.evaluate(IMAGES_LOADED)
            screenshot_with_retries(page, screenshot)
        finally:
            browser.close()
    return visit


def screenshot_with_retries(page, screenshot: Path) -> None:
    """A full-page screenshot. Headless Chromium now and then fails to capture a frame on a busy
    machine ("Unable to capture screenshot"); that says nothing about the page, so try again."""
    from playwright.sync_api import Error

    for attempt in range(1, SCREENSHOT_TRIES + 1):
        try:
            page.screenshot(path=str(screenshot), full_page=True)
            return
        except Error as error:
            if attempt == SCREENSHOT_TRIES or "Unable to capture screenshot" not in str(error):
                raise
            page.wait_for_timeout(500 * attempt)
