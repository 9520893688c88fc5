"""Check ``lapkit report``'s outputs as a person sees them.

The HTML report is opened in a real headless Chromium (Debian's ``chromium``, driven by
Playwright for Python through ``executable_path``; no ``playwright install``), and the PDF is
rendered with poppler (``pdftoppm``, ``pdfinfo``, ``pdftotext``). Nothing here trusts the
generator: it looks at pixels, at what the browser loaded, and at what it logged.

HTML::

    with Browser() as browser:                      # one Chromium for many checks
        report = check_html("report.html", screenshot_dir=tmp, browser=browser)
    report.console_errors, report.page_errors      # console.error(...) / uncaught exceptions
    report.requests                                # every fetch other than file:, data:, ...
    report.images                                  # alt, complete, natural size, shown width
    report.views[390].overflows                    # wider than a phone?
    report.views[1280].ink, .screenshot, .tables   # non-blank?  full-page PNG; <table> count
    report.problems()                              # all of the above as readable lines

``check_html`` without ``browser=`` launches (and closes) its own Chromium.

PDF::

    pdf_info("report.pdf")       # {"pages": 4, "page_sizes_pt": [(595.4, 841.7), ...], ...}
    pdf_pages("report.pdf")      # one RGB uint8 array per page (pdftoppm, 50 dpi)
    pdf_page_texts("report.pdf") # one string per page (pdftotext)
    pdf_text_contains(text, t)   # t on the page, tolerant of pdftotext's quirks
    ink_fraction(image)          # share of pixels that are not background (white)

Tests call :func:`require_chromium` / :func:`require_poppler`: a missing tool skips the test on
a developer's machine but fails it when the environment variable ``CI`` is set, so that CI
cannot pass by skipping.

Command line (the README's screenshot; ``check`` prints a :class:`PageReport` as JSON)::

    python -m tests.report.pagecheck screenshot REPORT.html OUT.png --width 1280 [--height 900]
    python -m tests.report.pagecheck check REPORT.html [--out DIR] [--widths 1280,390]

The Chromium binary is ``$LAPKIT_CHROMIUM`` when set, else ``chromium`` (or
``chromium-browser``) on ``PATH``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# Chromium's switches. Without the background-networking ones Chromium phones home (component
# updates, sync, field trials), which on a machine without network shows up as refused
# connections; --disable-quic likewise. Playwright adds --headless itself (and
# --user-data-dir, a fresh temporary directory per Browser); listed here for the record.
LAUNCH_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",  # needed when running as root (CI containers)
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)

#: URL schemes that are not network: the report may use these, and only these.
LOCAL_SCHEMES: tuple[str, ...] = ("file:", "data:", "blob:", "about:")

#: Default viewport height of a check (the screenshots are full-page regardless).
VIEWPORT_HEIGHT = 900

#: A4 in PostScript points (1/72 in): 210 x 297 mm.
A4_PT = (595.276, 841.890)

POPPLER_TOOLS = ("pdftoppm", "pdfinfo", "pdftotext")

_LOAD_TIMEOUT_MS = 30_000


# -- availability ------------------------------------------------------------------------------


def find_chromium() -> str | None:
    """The Chromium executable: ``$LAPKIT_CHROMIUM``, else ``chromium``/``chromium-browser``."""
    override = os.environ.get("LAPKIT_CHROMIUM")
    if override:
        return shutil.which(override)
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    return None


def playwright_available() -> bool:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return False
    return True


def chromium_available() -> bool:
    """True when a Chromium executable and Playwright for Python are both there."""
    return find_chromium() is not None and playwright_available()


def poppler_available() -> bool:
    """True when ``pdftoppm``, ``pdfinfo`` and ``pdftotext`` are all on ``PATH``."""
    return all(shutil.which(tool) for tool in POPPLER_TOOLS)


def in_ci() -> bool:
    """True when ``$CI`` is set (to anything but empty, ``0`` or ``false``)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def skip_or_fail(reason: str) -> None:
    """Inside a test: ``pytest.skip(reason)`` locally, ``pytest.fail(reason)`` under ``$CI``."""
    import pytest

    if in_ci():
        pytest.fail(f"{reason} (CI is set: these checks must run; see .ci/run)")
    pytest.skip(reason)


def require_chromium() -> None:
    """Skip (locally) or fail (CI) the calling test unless Chromium and Playwright are there."""
    if find_chromium() is None:
        skip_or_fail("no Chromium on PATH (Debian: apt-get install chromium)")
    if not playwright_available():
        skip_or_fail("Playwright for Python is not installed (pip install -e '.[test]')")


def require_poppler() -> None:
    """Skip (locally) or fail (CI) the calling test unless poppler's tools are on PATH."""
    missing = [tool for tool in POPPLER_TOOLS if not shutil.which(tool)]
    if missing:
        skip_or_fail(f"missing {', '.join(missing)} (Debian: apt-get install poppler-utils)")


# -- pixels ------------------------------------------------------------------------------------


def load_png(path: str | os.PathLike) -> np.ndarray:
    """A PNG as an RGB ``uint8`` array (H x W x 3); transparency composited over white."""
    from PIL import Image  # a dependency of matplotlib, hence always present

    with Image.open(path) as img:
        if img.mode in ("RGBA", "LA", "P", "PA"):
            rgba = img.convert("RGBA")
            white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
            img = Image.alpha_composite(white, rgba)
        return np.asarray(img.convert("RGB"), dtype=np.uint8)


def ink_fraction(
    image: np.ndarray,
    *,
    background: Sequence[int] = (255, 255, 255),
    tolerance: int = 10,
) -> float:
    """Share of pixels that differ from ``background`` by more than ``tolerance`` in a channel.

    ``image`` is H x W (grey), H x W x 3 (RGB) or H x W x 4 (RGBA, composited over white),
    ``uint8`` or float in [0, 1]. A blank white page gives 0.0, a page of text a few percent,
    one full of plots tens of percent.
    """
    arr = np.asarray(image)
    if arr.size == 0:
        return 0.0
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 3, 4):
        raise ValueError(f"expected an H x W, H x W x 3 or H x W x 4 image, got {arr.shape}")
    if arr.dtype == np.uint8 and arr.shape[2] != 4:  # the common case, kept cheap
        rgb = arr.astype(np.int16)
    else:
        rgb = arr.astype(np.float64)
        if np.issubdtype(arr.dtype, np.floating) and rgb.max(initial=0.0) <= 1.0:
            rgb = rgb * 255.0
        if arr.shape[2] == 4:
            alpha = rgb[..., 3:4] / 255.0
            rgb = rgb[..., :3] * alpha + 255.0 * (1.0 - alpha)
    if rgb.shape[2] == 1:
        rgb = np.repeat(rgb, 3, axis=2)
    bg = np.asarray(background, dtype=rgb.dtype)
    ink = (np.abs(rgb - bg) > tolerance).any(axis=2)
    return float(ink.mean())


# -- HTML in Chromium --------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageInfo:
    """One ``<img>`` as the browser has it after the page's ``load`` event."""

    alt: str | None  # None: no alt attribute at all
    src: str  # data: URLs shortened to their media type and length
    complete: bool
    natural_width: int
    natural_height: int
    displayed_width: float  # CSS px, as laid out
    displayed_height: float

    @property
    def loaded(self) -> bool:
        """Decoded and non-empty (``complete`` alone is also true for a failed image)."""
        return self.complete and self.natural_width > 0 and self.natural_height > 0


@dataclass(frozen=True)
class ViewReport:
    """The page at one viewport width."""

    width: int  # viewport width, CSS px
    height: int  # viewport height, CSS px
    screenshot: Path  # full-page PNG
    ink: float  # ink_fraction of the screenshot
    scroll_width: int  # max(documentElement, body).scrollWidth
    inner_width: int  # window.innerWidth
    tables: int  # number of <table> elements
    images: tuple[ImageInfo, ...]
    overflowing: tuple[str, ...] = ()  # the deepest elements past the right edge (<= 8)

    @property
    def overflows(self) -> bool:
        """Wider than the window: the reader has to scroll sideways."""
        return self.scroll_width > self.inner_width + 1


@dataclass(frozen=True)
class PageReport:
    """What a person (and the browser's console) gets from one HTML file."""

    path: Path
    url: str
    title: str
    console_errors: tuple[str, ...]  # console messages of type "error", all widths, deduplicated
    page_errors: tuple[str, ...]  # uncaught exceptions
    requests: tuple[str, ...]  # URLs fetched other than LOCAL_SCHEMES (all were blocked)
    views: dict[int, ViewReport] = field(default_factory=dict)

    @property
    def images(self) -> tuple[ImageInfo, ...]:
        """The images at the first width checked."""
        return next(iter(self.views.values())).images if self.views else ()

    @property
    def broken_images(self) -> list[ImageInfo]:
        """Images not loaded at some width."""
        seen: dict[tuple, ImageInfo] = {}
        for view in self.views.values():
            for im in view.images:
                if not im.loaded:
                    seen.setdefault((im.src, im.alt), im)
        return list(seen.values())

    def problems(self, *, min_ink: float = 0.02) -> list[str]:
        """Everything a reader would notice, one line each; [] for a clean page."""
        out = [f"console error: {m}" for m in self.console_errors]
        out += [f"page error: {m}" for m in self.page_errors]
        out += [f"network request: {u}" for u in self.requests]
        out += [
            f"image not loaded: {im.src} (alt={im.alt!r}, complete={im.complete}, "
            f"natural {im.natural_width}x{im.natural_height})"
            for im in self.broken_images
        ]
        for w, view in self.views.items():
            if view.ink <= min_ink:
                out.append(f"{w} px: looks blank (ink {view.ink:.4f} <= {min_ink})")
            if view.overflows:
                culprits = "; ".join(view.overflowing) or "no element found"
                out.append(
                    f"{w} px: overflows horizontally (scrollWidth {view.scroll_width} > "
                    f"innerWidth {view.inner_width}): {culprits}"
                )
        return out

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["path"] = str(self.path)
        data["views"] = {}
        for w, view in self.views.items():
            v = asdict(view)
            v["screenshot"] = str(view.screenshot)
            v["overflows"] = view.overflows
            data["views"][str(w)] = v
        data["problems"] = self.problems()
        return data


_PAGE_FACTS_JS = """() => {
  const short = (s) => s.startsWith("data:")
      ? s.slice(0, Math.max(s.indexOf(","), 0)) + ",... (" + s.length + " chars)" : s;
  const images = Array.from(document.images, (im) => {
    const r = im.getBoundingClientRect();
    return {alt: im.getAttribute("alt"), src: short(im.currentSrc || im.src || ""),
            complete: im.complete, natural_width: im.naturalWidth,
            natural_height: im.naturalHeight, displayed_width: r.width,
            displayed_height: r.height};
  });
  const de = document.documentElement, body = document.body, iw = window.innerWidth;
  // The deepest elements sticking out to the right (not counting the content of
  // horizontally scrolling boxes, which the page itself does not overflow with).
  const name = (el) => {
    let d = el.tagName.toLowerCase() + (el.id ? "#" + el.id : "");
    for (const c of el.classList) d += "." + c;
    return d;
  };
  const describe = (el, r) => {
    const d = (el.parentElement ? name(el.parentElement) + " > " : "") + name(el);
    const text = (el.textContent || "").trim().replace(/\\s+/g, " ").slice(0, 40);
    return d + " (right edge " + Math.round(r.right) + " px" + (text ? ', "' + text + '"' : "")
        + ")";
  };
  const clips = (el) => ["auto", "scroll", "hidden", "clip"].includes(
      getComputedStyle(el).overflowX);
  const clipped = (el) => {
    for (let a = el.parentElement; a && a !== body && a !== de; a = a.parentElement)
      if (clips(a)) return true;
    return false;
  };
  let over = Array.from(body ? body.querySelectorAll("*") : [], (el) => [el,
      el.getBoundingClientRect()]).filter(([el, r]) => r.width > 0 && r.right > iw + 1
      && !clipped(el));
  over = over.filter(([el]) => !over.some(([o]) => o !== el && el.contains(o)))
      .map(([el, r]) => describe(el, r));
  return {images: images, title: document.title, overflowing: over.slice(0, 8),
          scroll_width: Math.max(de.scrollWidth, body ? body.scrollWidth : 0),
          inner_width: window.innerWidth,
          tables: document.querySelectorAll("table").length};
}"""

# Web fonts ready and two animation frames: layout has settled before anything is measured.
_SETTLE_JS = """() => document.fonts.ready.then(() => new Promise(
    (done) => requestAnimationFrame(() => requestAnimationFrame(() => done(true)))))"""


def _is_local(url: str) -> bool:
    return url.lower().startswith(LOCAL_SCHEMES)


class Browser:
    """One headless Chromium with a fresh temporary profile; a context manager.

    Every page it opens has every non-local request (http, https, ws, ...) recorded and
    aborted, so a check never reaches the network and never waits on it.
    """

    def __init__(self, executable: str | None = None) -> None:
        self.executable = executable or find_chromium()
        if self.executable is None:
            raise RuntimeError("no Chromium found (set LAPKIT_CHROMIUM or install chromium)")
        from playwright.sync_api import sync_playwright

        self._profile = tempfile.mkdtemp(prefix="lapkit-pagecheck-")
        self._pw = sync_playwright().start()
        try:
            self.context = self._pw.chromium.launch_persistent_context(
                self._profile,
                executable_path=self.executable,
                headless=True,
                args=[a for a in LAUNCH_ARGS if a != "--headless"],
                viewport={"width": 1280, "height": VIEWPORT_HEIGHT},
                device_scale_factor=1,
            )
        except BaseException:
            self._pw.stop()
            shutil.rmtree(self._profile, ignore_errors=True)
            raise
        self._blocked: list[str] = []
        self.context.route(lambda url: not _is_local(url), self._block)
        for page in self.context.pages:  # the persistent context's initial about:blank
            page.close()

    def _block(self, route, request) -> None:
        self._blocked.append(request.url)
        route.abort("blockedbyclient")

    @property
    def version(self) -> str:
        return self.context.browser.version if self.context.browser else ""

    def open(self, url: str, *, width: int, height: int = VIEWPORT_HEIGHT) -> _OpenPage:
        """Load ``url`` at the given viewport and wait until it has settled."""
        page = self.context.new_page()
        opened = _OpenPage(page)
        page.set_viewport_size({"width": width, "height": height})
        page.goto(url, wait_until="load", timeout=_LOAD_TIMEOUT_MS)
        page.evaluate(_SETTLE_JS)
        opened.requests.extend(self._blocked)
        self._blocked.clear()
        return opened

    def close(self) -> None:
        try:
            self.context.close()
        finally:
            self._pw.stop()
            shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _OpenPage:
    """A Playwright page and what it logged: console errors, page errors, non-local fetches."""

    def __init__(self, page) -> None:
        self.page = page
        self.console_errors: list[str] = []
        self.page_errors: list[str] = []
        self.requests: list[str] = []
        page.on("console", self._on_console)
        page.on("pageerror", lambda exc: self.page_errors.append(str(exc)))
        page.on("request", self._on_request)
        page.on("websocket", lambda ws: self.requests.append(ws.url))

    def _on_console(self, msg) -> None:
        if msg.type == "error":
            loc = msg.location or {}
            where = f" ({loc.get('url', '')}:{loc.get('lineNumber', '')})" if loc else ""
            self.console_errors.append(msg.text + where)

    def _on_request(self, request) -> None:
        if not _is_local(request.url):
            self.requests.append(request.url)

    def close(self) -> None:
        self.page.close()


def _unique(items: Iterable[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(items))


def check_html(
    html_path: str | os.PathLike,
    *,
    widths: Sequence[int] = (1280, 390),
    screenshot_dir: str | os.PathLike,
    height: int = VIEWPORT_HEIGHT,
    browser: Browser | None = None,
) -> PageReport:
    """Open ``html_path`` (a file:// URL) at each width and report what a reader gets.

    Writes ``<screenshot_dir>/<stem>-<width>.png`` (full page) per width. ``browser``: a
    :class:`Browser` to reuse (else one is launched and closed here).
    """
    path = Path(html_path).resolve()
    if not path.is_file():
        raise FileNotFoundError(path)
    if not widths:
        raise ValueError("at least one width")
    shots = Path(screenshot_dir)
    shots.mkdir(parents=True, exist_ok=True)
    own = browser is None
    browser = browser or Browser()
    console: list[str] = []
    errors: list[str] = []
    requests: list[str] = []
    views: dict[int, ViewReport] = {}
    title = ""
    try:
        for width in widths:
            opened = browser.open(path.as_uri(), width=int(width), height=height)
            try:
                facts = opened.page.evaluate(_PAGE_FACTS_JS)
                shot = shots / f"{path.stem}-{int(width)}.png"
                opened.page.screenshot(path=str(shot), full_page=True)
            finally:
                opened.close()
            console += opened.console_errors
            errors += opened.page_errors
            requests += opened.requests
            title = facts["title"]
            views[int(width)] = ViewReport(
                width=int(width),
                height=height,
                screenshot=shot,
                ink=ink_fraction(load_png(shot)),
                scroll_width=int(facts["scroll_width"]),
                inner_width=int(facts["inner_width"]),
                tables=int(facts["tables"]),
                images=tuple(ImageInfo(**im) for im in facts["images"]),
                overflowing=tuple(facts["overflowing"]),
            )
    finally:
        if own:
            browser.close()
    return PageReport(
        path=path,
        url=path.as_uri(),
        title=title,
        console_errors=_unique(console),
        page_errors=_unique(errors),
        requests=_unique(requests),
        views=views,
    )


def screenshot_html(
    html_path: str | os.PathLike,
    png_path: str | os.PathLike,
    *,
    width: int = 1280,
    height: int = VIEWPORT_HEIGHT,
    browser: Browser | None = None,
) -> tuple[Path, list[str]]:
    """A viewport-sized (not full-page) screenshot of the top of the page.

    Returns the PNG's path and the problems seen while loading (console/page errors, fetches).
    """
    path = Path(html_path).resolve()
    if not path.is_file():
        raise FileNotFoundError(path)
    out = Path(png_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    own = browser is None
    browser = browser or Browser()
    try:
        opened = browser.open(path.as_uri(), width=width, height=height)
        try:
            opened.page.screenshot(path=str(out), full_page=False)
        finally:
            opened.close()
    finally:
        if own:
            browser.close()
    problems = [f"console error: {m}" for m in _unique(opened.console_errors)]
    problems += [f"page error: {m}" for m in _unique(opened.page_errors)]
    problems += [f"network request: {u}" for u in _unique(opened.requests)]
    return out, problems


# -- PDF with poppler --------------------------------------------------------------------------


def _run(cmd: Sequence[str]) -> str:
    tool = shutil.which(cmd[0])
    if tool is None:
        raise FileNotFoundError(f"{cmd[0]} not on PATH (Debian: apt-get install poppler-utils)")
    result = subprocess.run([tool, *cmd[1:]], capture_output=True, text=True, timeout=120)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({result.returncode}): {result.stderr}")
    return result.stdout


def pdf_info(pdf_path: str | os.PathLike) -> dict[str, Any]:
    """``pdfinfo`` of the file, every page's size included.

    Returns ``{"pages": N, "page_size_pt": (w, h) of page 1, "page_sizes_pt": [(w, h), ...],
    "rotations": [deg, ...], "raw": {field: value}}``; sizes in points (1/72 in) as displayed
    (a page rotated by 90 or 270 degrees has its width and height swapped).
    """
    pdf = str(Path(pdf_path))
    raw: dict[str, str] = {}
    for line in _run(["pdfinfo", pdf]).splitlines():
        key, sep, value = line.partition(":")
        if sep:
            raw[key.strip()] = value.strip()
    pages = int(raw.get("Pages", "0"))
    sizes: list[tuple[float, float]] = []
    rotations: list[int] = []
    if pages:
        per_page = _run(["pdfinfo", "-f", "1", "-l", str(pages), pdf])
        size_re = re.compile(r"^Page\s+(\d+)\s+size:\s+([\d.]+)\s+x\s+([\d.]+)", re.M)
        rot_re = re.compile(r"^Page\s+(\d+)\s+rot:\s+(-?\d+)", re.M)
        rot = {int(n): int(r) % 360 for n, r in rot_re.findall(per_page)}
        for n, w, h in size_re.findall(per_page):
            r = rot.get(int(n), 0)
            rotations.append(r)
            sizes.append((float(h), float(w)) if r in (90, 270) else (float(w), float(h)))
    return {
        "pages": pages,
        "page_size_pt": sizes[0] if sizes else None,
        "page_sizes_pt": sizes,
        "rotations": rotations,
        "raw": raw,
    }


def a4_orientation(
    width_pt: float, height_pt: float, *, tolerance_pt: float = 1.0
) -> str | None:
    """``"portrait"`` or ``"landscape"`` for A4 (595 x 842 pt within tolerance), else None."""
    short, long_ = A4_PT
    if abs(width_pt - short) <= tolerance_pt and abs(height_pt - long_) <= tolerance_pt:
        return "portrait"
    if abs(width_pt - long_) <= tolerance_pt and abs(height_pt - short) <= tolerance_pt:
        return "landscape"
    return None


def pdf_pages(pdf_path: str | os.PathLike, *, dpi: int = 50) -> list[np.ndarray]:
    """Every page rendered by ``pdftoppm`` at ``dpi``, as RGB ``uint8`` arrays, in order."""
    pdf = Path(pdf_path).resolve()
    if not pdf.is_file():
        raise FileNotFoundError(pdf)
    with tempfile.TemporaryDirectory(prefix="lapkit-pdftoppm-") as tmp:
        _run(["pdftoppm", "-r", str(int(dpi)), "-png", str(pdf), str(Path(tmp) / "page")])
        files = sorted(Path(tmp).glob("page-*.png"), key=lambda p: int(p.stem.rsplit("-", 1)[1]))
        return [load_png(f) for f in files]


def pdf_page_texts(pdf_path: str | os.PathLike) -> list[str]:
    """The text of every page (``pdftotext``; pages end in form feeds), in order."""
    text = _run(["pdftotext", "-enc", "UTF-8", str(Path(pdf_path)), "-"])
    pages = text.split("\f")
    if pages and not pages[-1].strip():
        pages = pages[:-1]
    return pages


def normalize_space(text: str) -> str:
    """Runs of whitespace (line breaks included) as one space; for comparing extracted text."""
    return " ".join(text.split())


def text_key(text: str) -> str:
    """A loose form of ``text`` for matching what ``pdftotext`` extracts.

    Compatibility-decomposed, combining marks dropped, whitespace squashed and runs of one
    character squashed to one. The last two absorb pdftotext's quirks: a matplotlib title
    drawn as "Friction μ̂ along s" (μ + U+0302 in plain text) comes back as "μ̂μ̂".
    """
    s = unicodedata.normalize("NFKD", text)
    s = "".join(c for c in s if not unicodedata.combining(c))
    return re.sub(r"(.)\1+", r"\1", normalize_space(s))


def pdf_text_contains(page_text: str, wanted: str) -> bool:
    """Does the extracted ``page_text`` show ``wanted``: exactly (whitespace and Unicode
    normalised) or, failing that, by :func:`text_key`."""
    def exact(t: str) -> str:
        return normalize_space(unicodedata.normalize("NFC", t))

    return exact(wanted) in exact(page_text) or text_key(wanted) in text_key(page_text)


# -- command line ------------------------------------------------------------------------------


def _widths(text: str) -> list[int]:
    return [int(w) for w in text.split(",") if w.strip()]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tests.report.pagecheck",
        description="Look at lapkit's HTML report in headless Chromium.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    shot = sub.add_parser("screenshot", help="a viewport (not full-page) PNG of the report")
    shot.add_argument("html", type=Path)
    shot.add_argument("png", type=Path)
    shot.add_argument("--width", type=int, default=1280)
    shot.add_argument("--height", type=int, default=VIEWPORT_HEIGHT)
    check = sub.add_parser("check", help="check_html as JSON; exit 1 when there are problems")
    check.add_argument("html", type=Path)
    check.add_argument("--out", type=Path, default=None, help="screenshot directory")
    check.add_argument("--widths", type=_widths, default=[1280, 390])
    args = parser.parse_args(argv)

    if not chromium_available():
        print("pagecheck: needs Chromium (apt-get install chromium) and Playwright "
              "(pip install -e '.[test]')", file=sys.stderr)
        return 2
    if not args.html.is_file():
        print(f"pagecheck: no such file: {args.html}", file=sys.stderr)
        return 2
    if args.command == "screenshot":
        out, problems = screenshot_html(args.html, args.png, width=args.width,
                                        height=args.height)
        ink = ink_fraction(load_png(out))
        print(f"wrote {out} ({args.width} x {args.height} px, ink {ink:.3f})")
        for line in problems:
            print(f"warning: {line}", file=sys.stderr)
        return 0
    out_dir = args.out or Path(tempfile.mkdtemp(prefix="lapkit-pagecheck-shots-"))
    report = check_html(args.html, widths=args.widths, screenshot_dir=out_dir)
    print(json.dumps(report.to_dict(), indent=2))
    return 1 if report.problems() else 0


if __name__ == "__main__":
    sys.exit(main())
