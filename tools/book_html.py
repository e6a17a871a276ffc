"""Check a built book the way a reader sees it: math typeset offline, tables rendered as tables.

After the book command (README), run::

    python tools/book_html.py _build/html                 # every page of the book
    python tools/book_html.py _build/html --screenshot shot.png --page book/01_gaussian_products.html

Each page is checked twice:

- **statically** (no browser): no script or stylesheet is loaded at page load from another host
  (a CDN), no paragraph starts with ``|`` (a Markdown table printed as text), and no glued number
  shows as ``np.float64(…)`` (a numpy scalar glued and shown by its repr);
- **rendered**, when Chromium is installed (``apt-get install -y chromium``): the page is opened
  headless from ``file://`` with every host name unresolvable (the network off), and after its
  scripts ran every math element must hold a typeset ``mjx-container``, no raw ``\\(`` / ``\\[``
  / ``$$`` may be left in the prose, and again no paragraph may start with ``|``.

Exit status 1 when any page has a problem; each problem is printed with its page.
"""

from __future__ import annotations

import argparse
import pathlib
import re
import shutil
import subprocess
import sys

from bs4 import BeautifulSoup

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
# Every host name resolves to "not found": the page gets what the build ships, nothing else.
OFFLINE_FLAGS = ('--host-resolver-rules=MAP * ~NOTFOUND', "--headless", "--no-sandbox", "--disable-gpu",
                 "--hide-scrollbars")
SCRIPT_BUDGET_MS = 15_000  # virtual time the page's scripts get to typeset (MathJax runs asynchronously)
BROWSER_TIMEOUT_S = 300  # a page renders in seconds; minutes only on a machine under heavy load
RAW_TEX = re.compile(r"\\\(|\\\[|\$\$")
# a plain {glue} role shows a numpy scalar by its repr, np.float64(...) (with a format spec that fails,
# myst-nb warns and shows nothing: the -W of the book command catches that one)
UNFORMATTED_GLUE = re.compile(r"np\.(?:float|int)\d+\([^)]*\)")
NOT_PROSE = ("pre", "code", "script", "style", "textarea", "mjx-container", "mjx-assistive-mml")


def find_browser() -> str | None:
    """Path of a Chromium-family browser on PATH, or None."""
    return next((path for name in BROWSERS if (path := shutil.which(name))), None)


def _soup(html: str) -> BeautifulSoup:
    return BeautifulSoup(html, "html.parser")


def _table_paragraphs(soup: BeautifulSoup) -> list[str]:
    return [p.get_text(" ", strip=True)[:60] for p in soup.find_all("p") if p.get_text(strip=True).startswith("|")]


def static_problems(html: str) -> list[str]:
    """Problems visible in the HTML file itself: remote assets loaded at page load, tables as text."""
    soup = _soup(html)
    problems = []
    remote = re.compile(r"^(https?:)?//")
    for tag, attr in (("script", "src"), ("link", "href"), ("img", "src")):
        for node in soup.find_all(tag):
            url = node.get(attr) or ""
            if tag == "link" and not {"stylesheet", "preload"} & set(node.get("rel") or []):
                continue  # canonical/next/prev links load nothing
            if remote.match(url):
                problems.append(f"loads {tag} from another host: {url}")
    problems += [f"paragraph starts with '|' (table printed as text): {t!r}" for t in _table_paragraphs(soup)]
    for tag in soup.find_all(NOT_PROSE) + soup.select(".cell_output"):
        tag.decompose()  # cell outputs may print numpy reprs; the prose may not
    text = (soup.body or soup).get_text(" ")
    problems += [f"a glued value printed unformatted: {m.group(0)!r}" for m in UNFORMATTED_GLUE.finditer(text)]
    return problems


def rendered_dom(page: pathlib.Path, browser: str) -> str:
    """The page's DOM after its scripts ran, opened from file:// with the network off."""
    out = subprocess.run([browser, *OFFLINE_FLAGS, f"--virtual-time-budget={SCRIPT_BUDGET_MS}", "--dump-dom",
                          page.resolve().as_uri()], capture_output=True, text=True, timeout=BROWSER_TIMEOUT_S)
    if out.returncode != 0 or "<html" not in out.stdout:
        raise RuntimeError(f"{browser} could not render {page} (exit {out.returncode}): {out.stderr[-500:]}")
    return out.stdout


def rendered_problems(dom: str) -> tuple[int, list[str]]:
    """(number of math elements, problems) of a rendered DOM: untypeset math, raw TeX, tables as text."""
    soup = _soup(dom)
    math = soup.select(".math")
    problems = [f"math not typeset: {m.get_text(strip=True)[:60]!r}" for m in math if m.find("mjx-container") is None]
    for tag in soup.find_all(NOT_PROSE):
        tag.decompose()
    body = soup.body or soup
    leftovers = RAW_TEX.findall(body.get_text(" "))
    if leftovers:
        text = body.get_text(" ")
        first = RAW_TEX.search(text).start()
        problems.append(f"{len(leftovers)} raw TeX delimiter(s) left in the text, first: {text[first:first + 60]!r}")
    problems += [f"paragraph starts with '|' (table printed as text): {t!r}" for t in _table_paragraphs(soup)]
    return len(math), problems


def screenshot(page: pathlib.Path, out: pathlib.Path, browser: str, width: int = 1280, height: int = 1800) -> None:
    """A PNG of the page as rendered offline (the same flags as the check)."""
    subprocess.run([browser, *OFFLINE_FLAGS, f"--virtual-time-budget={SCRIPT_BUDGET_MS}",
                    f"--window-size={width},{height}", f"--screenshot={out.resolve()}", page.resolve().as_uri()],
                   capture_output=True, timeout=BROWSER_TIMEOUT_S, check=True)


def book_pages(html_dir: pathlib.Path) -> list[pathlib.Path]:
    """The chapter pages of a built book (``book/*.html``)."""
    return sorted((html_dir / "book").glob("*.html"))


def check_page(page: pathlib.Path, browser: str | None) -> dict:
    """Static and (with a browser) rendered problems of one page."""
    problems = static_problems(page.read_text(encoding="utf-8"))
    n_math = None
    if browser:
        n_math, rendered = rendered_problems(rendered_dom(page, browser))
        problems += [p for p in rendered if p not in problems]
    return {"page": page, "math": n_math, "problems": problems}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("html_dir", type=pathlib.Path, help="the built book, e.g. _build/html")
    parser.add_argument("--page", action="append", help="a page under html_dir (repeatable); default: book/*.html")
    parser.add_argument("--screenshot", type=pathlib.Path, help="write a PNG of the (first) page, rendered offline")
    args = parser.parse_args(argv)
    pages = [args.html_dir / p for p in args.page] if args.page else book_pages(args.html_dir)
    if not pages:
        print(f"no pages under {args.html_dir}/book: build the book first (README)", file=sys.stderr)
        return 2
    browser = find_browser()
    if browser is None:
        print("no Chromium on PATH (apt-get install -y chromium): static checks only", file=sys.stderr)
    failed = 0
    for page in pages:
        result = check_page(page, browser)
        math = "" if result["math"] is None else f", {result['math']} math elements typeset offline"
        print(f"{'FAIL' if result['problems'] else 'ok  '} {page.relative_to(args.html_dir)}{math}")
        for problem in result["problems"]:
            print(f"     {problem}")
        failed += bool(result["problems"])
    if args.screenshot and browser:
        screenshot(pages[0], args.screenshot, browser)
        print(f"screenshot of {pages[0].relative_to(args.html_dir)}: {args.screenshot}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
