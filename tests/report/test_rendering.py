"""``lapkit report``'s outputs as a person sees them: the HTML in headless Chromium at a
desktop and a phone width, the PDF rendered page by page with poppler.

Uses the session fixture ``report_files`` (tests/report/conftest.py): ``.html``, ``.pdf``,
``.pdf_page_titles`` (one per PDF page) and ``.figure_count``. One Chromium launch and one
``check_html`` for the module; screenshots land in a tmp directory named in the failures.
Without Chromium or poppler the tests skip, except under ``$CI``, where they fail.
"""

from __future__ import annotations

import pytest

from . import pagecheck

DESKTOP, PHONE = 1280, 390
MIN_HTML_INK = 0.02  # a blank or nearly blank page is below this
MIN_PDF_INK = 0.005
PDF_DPI = 50


@pytest.fixture(scope="module")
def page(report_files, tmp_path_factory) -> pagecheck.PageReport:
    pagecheck.require_chromium()
    shots = tmp_path_factory.mktemp("report-screenshots")
    return pagecheck.check_html(report_files.html, widths=(DESKTOP, PHONE), screenshot_dir=shots)


@pytest.fixture(scope="module")
def pdf(report_files):
    pagecheck.require_poppler()
    info = pagecheck.pdf_info(report_files.pdf)
    return {
        "info": info,
        "pages": pagecheck.pdf_pages(report_files.pdf, dpi=PDF_DPI),
        "texts": pagecheck.pdf_page_texts(report_files.pdf),
    }


# -- HTML --------------------------------------------------------------------------------------


def test_every_figure_is_an_image_that_loaded(page, report_files):
    images = page.images
    assert len(images) == report_files.figure_count, [im.alt for im in images]
    assert page.broken_images == [], page.problems()
    for width, view in page.views.items():
        for im in view.images:
            assert im.loaded, (width, im)
            assert im.displayed_width > 0 and im.displayed_height > 0, (width, im)  # not hidden


def test_no_console_errors_or_uncaught_exceptions(page):
    assert page.console_errors == ()
    assert page.page_errors == ()


def test_fetches_nothing(page):
    """Self-contained: no request other than file: and data: (all others were blocked)."""
    assert page.requests == ()


@pytest.mark.parametrize("width", [DESKTOP, PHONE])
def test_not_blank(page, width):
    view = page.views[width]
    assert view.ink > MIN_HTML_INK, f"{view.screenshot} looks blank (ink {view.ink:.4f})"


def test_fits_a_phone(page):
    view = page.views[PHONE]
    assert not view.overflows, (
        f"{view.screenshot}: scrollWidth {view.scroll_width} > innerWidth {view.inner_width}; "
        f"sticking out: {'; '.join(view.overflowing)}"
    )


def test_has_real_tables(page):
    assert page.views[DESKTOP].tables >= 1
    assert page.views[PHONE].tables == page.views[DESKTOP].tables


# -- PDF ---------------------------------------------------------------------------------------


def test_pdf_page_count(pdf, report_files):
    assert pdf["info"]["pages"] == len(report_files.pdf_page_titles)
    assert len(pdf["pages"]) == len(report_files.pdf_page_titles)


def test_pdf_pages_are_a4(pdf):
    sizes = pdf["info"]["page_sizes_pt"]
    assert len(sizes) == pdf["info"]["pages"]
    bad = [(i + 1, size) for i, size in enumerate(sizes) if pagecheck.a4_orientation(*size) is None]
    assert bad == [], "pages not A4 (page, (w, h) pt)"


def test_pdf_pages_have_ink(pdf):
    inks = [pagecheck.ink_fraction(image) for image in pdf["pages"]]
    blank = [(i + 1, round(ink, 5)) for i, ink in enumerate(inks) if ink <= MIN_PDF_INK]
    assert blank == [], f"(nearly) blank pages at {PDF_DPI} dpi (page, ink)"


def test_pdf_page_titles(pdf, report_files):
    texts = pdf["texts"]
    assert len(texts) == len(report_files.pdf_page_titles)
    missing = [
        (i + 1, title, pagecheck.normalize_space(text)[:120])
        for i, (title, text) in enumerate(zip(report_files.pdf_page_titles, texts, strict=True))
        if not pagecheck.pdf_text_contains(text, title)
    ]
    assert missing == [], "page titles not in the page's text (page, title, text)"
