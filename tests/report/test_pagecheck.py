"""The page checker itself: it passes a good page and catches each kind of bad one.

Tiny HTML pages (and PDFs) are built in tmp directories; one Chromium serves the module.
"""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest

from . import pagecheck
from .pagecheck import Browser, check_html

# -- pages ---------------------------------------------------------------------------------


def _png_data_uri(width: int = 120, height: int = 60) -> str:
    """A small opaque PNG (dark bars on white) as a data: URI."""
    from PIL import Image

    arr = np.full((height, width, 3), 255, dtype=np.uint8)
    arr[:, ::8] = (20, 60, 160)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


HEAD = (
    '<!doctype html><html lang="en"><head><meta charset="utf-8">'
    '<meta name="viewport" content="width=device-width, initial-scale=1">'
    "<title>{title}</title><style>body{{font: 16px sans-serif; margin: 8px}}"
    "img{{max-width: 100%; height: auto}} .ink{{background: #234; height: 300px}}"
    "</style></head><body>"
)


def _page(title: str, body: str) -> str:
    return HEAD.format(title=title) + body + "</body></html>"


GOOD_BODY = (
    "<h1>Good page</h1><div class='ink'></div>"
    f'<img alt="a figure" src="{_png_data_uri()}">'
    "<table><tr><th>lap</th><th>time</th></tr><tr><td>1</td><td>90.4</td></tr></table>"
)


@pytest.fixture(scope="module")
def browser():
    pagecheck.require_chromium()
    with Browser() as b:
        yield b


@pytest.fixture
def check(browser, tmp_path):
    """check_html on a page written from (title, body) in tmp_path, at 1280 and 390 px."""

    def run(name: str, body: str):
        html = tmp_path / f"{name}.html"
        html.write_text(_page(name, body), encoding="utf-8")
        return check_html(html, widths=(1280, 390), screenshot_dir=tmp_path / "shots",
                          browser=browser)

    return run


# -- HTML ----------------------------------------------------------------------------------


def test_good_page_passes_every_check(check):
    report = check("good", GOOD_BODY)
    assert report.problems() == []
    assert report.title == "good"
    assert set(report.views) == {1280, 390}
    (img,) = report.images
    assert img.loaded and img.alt == "a figure"
    assert (img.natural_width, img.natural_height) == (120, 60)
    assert img.displayed_width == pytest.approx(120)
    for width, view in report.views.items():
        assert view.screenshot.is_file()
        shot = pagecheck.load_png(view.screenshot)
        assert shot.shape[1] == width  # full page: as wide as the viewport...
        assert shot.shape[0] >= 300  # ...and at least as tall as the dark block
        assert view.ink > 0.02
        assert view.tables == 1
        assert not view.overflows


def test_broken_image_is_caught(check):
    report = check("broken", GOOD_BODY + '<img alt="lost" src="missing.png">')
    broken = report.broken_images
    assert [im.alt for im in broken] == ["lost"]
    assert broken[0].natural_width == 0
    assert len(report.images) == 2
    assert any("image not loaded" in p for p in report.problems())
    # Chromium also logs the failed load; still no network (it is a file: URL)
    assert report.console_errors
    assert report.requests == ()


def test_console_error_is_caught(check):
    report = check("console", GOOD_BODY + '<script>console.error("x")</script>')
    assert any(msg.startswith("x") for msg in report.console_errors)
    assert report.page_errors == ()
    assert any(p.startswith("console error: x") for p in report.problems())


def test_uncaught_exception_is_caught(check):
    report = check("throws", GOOD_BODY + '<script>throw new Error("boom")</script>')
    assert any("boom" in msg for msg in report.page_errors)
    assert any(p.startswith("page error:") for p in report.problems())


def test_too_wide_for_a_phone_is_caught(check):
    report = check("wide", GOOD_BODY + '<div class="wide" style="width: 1000px">a wide block</div>')
    assert not report.views[1280].overflows
    phone = report.views[390]
    assert phone.overflows
    assert phone.scroll_width >= 1000 and phone.inner_width == 390
    assert phone.overflowing == ('body > div.wide (right edge 1008 px, "a wide block")',)
    assert report.views[1280].overflowing == ()
    (problem,) = report.problems()
    assert problem.startswith("390 px: overflows horizontally") and "div.wide" in problem


def test_wide_content_in_a_scrolling_box_is_fine(check):
    report = check("scrollbox", GOOD_BODY + '<div style="overflow-x: auto">'
                   '<table style="width: 1000px"><tr><td>wide table</td></tr></table></div>')
    assert report.problems() == []
    assert report.views[390].tables == 2


def test_network_fetch_is_caught_and_blocked(check):
    report = check("fetches", GOOD_BODY + '<img alt="remote" src="http://example.invalid/a.png">')
    assert report.requests == ("http://example.invalid/a.png",)
    assert [im.alt for im in report.broken_images] == ["remote"]  # blocked, never loaded
    assert any(p == "network request: http://example.invalid/a.png" for p in report.problems())


def test_blank_page_is_caught(check):
    report = check("blank", "<p></p>")
    for view in report.views.values():
        assert view.ink < 0.001
        assert view.tables == 0
    assert report.images == ()
    assert sum("looks blank" in p for p in report.problems()) == 2


def test_viewport_screenshot(browser, tmp_path):
    html = tmp_path / "tall.html"
    html.write_text(_page("tall", GOOD_BODY + "<div style='height: 3000px'></div>"))
    out, problems = pagecheck.screenshot_html(html, tmp_path / "top.png", width=800, height=500,
                                              browser=browser)
    assert problems == []
    assert pagecheck.load_png(out).shape == (500, 800, 3)  # the viewport, not the full page


# -- pixels and PDF ------------------------------------------------------------------------


def test_ink_fraction():
    white = np.full((10, 10, 3), 255, np.uint8)
    assert pagecheck.ink_fraction(white) == 0.0
    half = white.copy()
    half[:5] = 0
    assert pagecheck.ink_fraction(half) == pytest.approx(0.5)
    assert pagecheck.ink_fraction(half[..., 0]) == pytest.approx(0.5)  # grey
    assert pagecheck.ink_fraction(half / 255.0) == pytest.approx(0.5)  # float in [0, 1]
    rgba = np.zeros((10, 10, 4), np.uint8)  # fully transparent: white paper
    assert pagecheck.ink_fraction(rgba) == 0.0
    assert pagecheck.ink_fraction(np.full((4, 4, 3), 250, np.uint8)) == 0.0  # within tolerance
    assert pagecheck.ink_fraction(np.full((4, 4, 3), 30, np.uint8), background=(30, 30, 30)) == 0


def test_a4_orientation():
    assert pagecheck.a4_orientation(595.276, 841.89) == "portrait"
    assert pagecheck.a4_orientation(595.44, 841.68) == "portrait"  # matplotlib's 8.27 x 11.69 in
    assert pagecheck.a4_orientation(841.89, 595.276) == "landscape"
    assert pagecheck.a4_orientation(612, 792) is None  # US Letter
    assert pagecheck.a4_orientation(597, 842) is None


@pytest.fixture(scope="module")
def sample_pdf(tmp_path_factory):
    """Three pages: A4 portrait with a plot, A4 landscape with a plot, US Letter left blank."""
    pagecheck.require_poppler()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    path = tmp_path_factory.mktemp("pdf") / "sample.pdf"
    with PdfPages(path) as pdf:
        for title, size, plot in [("Lap summary", (8.27, 11.69), True),
                                  ("Friction μ̂ along s", (11.69, 8.27), True),
                                  ("", (8.5, 11.0), False)]:
            fig = plt.figure(figsize=size)
            if plot:
                fig.suptitle(title)
                ax = fig.add_subplot()
                ax.plot(np.sin(np.linspace(0, 20, 200)), lw=3)
            pdf.savefig(fig)
            plt.close(fig)
    return path


def test_pdf_info(sample_pdf):
    info = pagecheck.pdf_info(sample_pdf)
    assert info["pages"] == 3
    sizes = info["page_sizes_pt"]
    assert len(sizes) == 3 and info["page_size_pt"] == sizes[0]
    assert [pagecheck.a4_orientation(*s) for s in sizes] == ["portrait", "landscape", None]
    assert sizes[2] == pytest.approx((612, 792))
    assert info["rotations"] == [0, 0, 0]


def test_pdf_pages_render_and_blank_page_has_no_ink(sample_pdf):
    pages = pagecheck.pdf_pages(sample_pdf, dpi=50)
    assert len(pages) == 3
    h0, w0 = pages[0].shape[:2]
    h1, w1 = pages[1].shape[:2]
    assert abs(h0 - 11.69 * 50) <= 1 and abs(w0 - 8.27 * 50) <= 1  # portrait: tall
    assert abs(h1 - 8.27 * 50) <= 1 and abs(w1 - 11.69 * 50) <= 1  # landscape: wide
    assert pagecheck.ink_fraction(pages[0]) > 0.005
    assert pagecheck.ink_fraction(pages[1]) > 0.005
    assert pagecheck.ink_fraction(pages[2]) == 0.0


def test_pdf_page_texts(sample_pdf):
    texts = pagecheck.pdf_page_texts(sample_pdf)
    assert len(texts) == 3
    assert pagecheck.pdf_text_contains(texts[0], "Lap summary")
    assert not pagecheck.pdf_text_contains(texts[1], "Lap summary")
    # pdftotext doubles "μ̂" (mu + combining circumflex) of a plain-text matplotlib title
    assert pagecheck.pdf_text_contains(texts[1], "Friction μ̂ along s")
    assert not pagecheck.pdf_text_contains(texts[1], "Friction μ̂ across s")
    assert not pagecheck.pdf_text_contains(texts[1], "Friction along s")
    assert pagecheck.normalize_space(texts[2]) == ""


def test_pdf_text_contains():
    assert pagecheck.pdf_text_contains("Lap\n  summary 1", "Lap summary")
    assert pagecheck.pdf_text_contains("Friction μ̂μ̂ along", "Friction μ̂ along")
    assert not pagecheck.pdf_text_contains("Lap sumary", "Lap summary x")
    assert not pagecheck.pdf_text_contains("Speed", "Friction")


def test_skip_or_fail_follows_ci(monkeypatch):
    monkeypatch.setenv("CI", "true")
    assert pagecheck.in_ci()
    with pytest.raises(pytest.fail.Exception, match="CI is set"):
        pagecheck.skip_or_fail("no tool")
    monkeypatch.setenv("CI", "")
    assert not pagecheck.in_ci()
    with pytest.raises(pytest.skip.Exception):
        pagecheck.skip_or_fail("no tool")
    monkeypatch.delenv("CI")
    monkeypatch.setenv("LAPKIT_CHROMIUM", "no-such-browser-here")
    assert pagecheck.find_chromium() is None and not pagecheck.chromium_available()
