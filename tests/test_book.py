"""The book builds strictly, and the built site is complete and self-contained.

One session-scoped build: the book's sources are copied into a temporary folder, the
notebook driver executes every notebook there with the short ``ci`` profile, and
``jupyter-book build -W -n --keep-going`` must succeed without a single warning. The tests
then read the HTML: every figure of every executed notebook is on its page, the tables are
there, the equations are numbered and the math markup is present with a MathJax bundled in
``_static``, and no script, style sheet, image or frame is loaded from another site.
A headless Chromium loads pages from disk and checks what a reader would see: a page that
is not blank, the figures, and math that MathJax has rendered.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
IN_CI = bool(os.environ.get("CI"))


# ------------------------------------------------------------------------------ the build
@pytest.fixture(scope="session")
def book(tmp_path_factory) -> dict:
    """Build the book once: ``{"src": copy of the sources, "html": built site, "log": output}``.

    The notebooks run with their defaults (the ``ci`` profile), so the figure notebooks keep
    their short training runs in their default results folder; ``pytest --nbval-lax
    notebooks/``, later in the same test run, finds them there instead of training again.
    """
    src = tmp_path_factory.mktemp("book-src")
    shutil.copy2(ROOT / "_config.yml", src / "_config.yml")
    shutil.copy2(ROOT / "_toc.yml", src / "_toc.yml")
    shutil.copytree(ROOT / "book", src / "book", ignore=shutil.ignore_patterns("executed", ".ipynb_checkpoints", "checkpoint.pt"))
    env = dict(os.environ)
    driver = subprocess.run(
        [sys.executable, "-m", "is_core.book", "--profile", "ci", "--output-dir", str(src / "book" / "executed")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600,
    )
    assert driver.returncode == 0, f"notebook driver failed:\n{driver.stdout[-4000:]}\n{driver.stderr[-8000:]}"
    jb = Path(sys.executable).with_name("jupyter-book")
    build = subprocess.run(
        [str(jb), "build", str(src), "-W", "-n", "--keep-going"],
        cwd=src, env=env, capture_output=True, text=True, timeout=900,
    )
    log = build.stdout + build.stderr
    assert build.returncode == 0, f"jupyter-book build failed (warnings are errors):\n{log[-10000:]}"
    return {"src": src, "html": src / "_build" / "html", "log": log}


def _pages(html: Path) -> list[Path]:
    return sorted(p for p in html.rglob("*.html") if "_static" not in p.parts)


class _Tags(HTMLParser):
    """Collects ``(tag, attrs)`` of every start tag."""

    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def _tags(path: Path) -> list[tuple[str, dict[str, str | None]]]:
    parser = _Tags()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser.tags


def test_build_prints_no_warning(book):
    assert not re.search(r"\bWARNING\b", book["log"]), book["log"][-6000:]
    assert (book["html"] / "index.html").is_file()


def test_every_toc_page_is_built(book):
    toc = (ROOT / "_toc.yml").read_text(encoding="utf-8")
    files = re.findall(r"(?:root|file):\s*(\S+)", toc)
    assert files, "no pages found in _toc.yml"
    for f in files:
        assert (book["html"] / f"{f}.html").is_file(), f"{f} is in _toc.yml but was not built"


def _png_count(cell: dict) -> int:
    return sum(1 for out in cell.get("outputs", []) if "image/png" in out.get("data", {}))


def test_every_figure_cell_stored_its_figure(book):
    """A cell that shows a figure must have stored it as PNG (a non-interactive backend such as
    ``matplotlib.use("Agg")`` in a notebook makes ``plt.show()`` store nothing)."""
    missing = []
    for nb_path in sorted((book["src"] / "book" / "executed").glob("*.ipynb")):
        nb = json.loads(nb_path.read_text(encoding="utf-8"))
        for k, cell in enumerate(nb["cells"]):
            src = "".join(cell["source"]) if cell["cell_type"] == "code" else ""
            if re.search(r"\bplt\.show\(|\bdisplay\(fig", src) and _png_count(cell) == 0:
                missing.append(f"{nb_path.stem}, cell {k}: {src.strip().splitlines()[-1]}")
    assert not missing, "figures missing from the executed notebooks (drop matplotlib.use('Agg')):\n" + "\n".join(missing)


def test_executed_notebooks_show_all_their_figures(book):
    executed = sorted((book["src"] / "book" / "executed").glob("*.ipynb"))
    assert executed, "the driver wrote no executed notebook"
    for nb_path in executed:
        nb = json.loads(nb_path.read_text(encoding="utf-8"))
        n_png = sum(_png_count(cell) for cell in nb["cells"] if cell["cell_type"] == "code")
        page = book["html"] / "book" / "executed" / f"{nb_path.stem}.html"
        assert page.is_file(), f"{nb_path.stem} was executed but has no page (add it to _toc.yml)"
        imgs = [a.get("src") or "" for tag, a in _tags(page) if tag == "img"]
        shown = [s for s in imgs if s.startswith("data:image/png") or s.endswith(".png")]
        assert len(shown) >= n_png, f"{page.name}: {n_png} figures in the notebook, {len(shown)} <img> on the page"
        for s in shown:
            if not s.startswith("data:"):
                assert (page.parent / s).resolve().is_file(), f"{page.name}: image {s} is missing"
        if nb_path.stem == "environments":
            assert n_png >= 1, "the environments notebook drew no figure"


def test_environments_page_has_its_tables(book):
    page = (book["html"] / "book" / "executed" / "environments.html").read_text(encoding="utf-8")
    assert page.count("<table") >= 2, "the settings/returns tables are missing"
    for env_id in ("PP-N3-v0", "CN-N3-v0", "TJ-N3-v0"):
        assert env_id in page
    assert "heuristic" in page and "random" in page
    assert "all checks passed" in page


def test_reproduction_table_lists_every_claim(book):
    page = (book["html"] / "book" / "reproduction.html").read_text(encoding="utf-8")
    assert "<table" in page
    for k in (1, 12, 22):
        assert f"<td><p>{k}</p></td>" in page, f"claim {k} is not listed"
    computed = (book["html"] / "book" / "executed" / "reproduction.html").read_text(encoding="utf-8")
    assert "<table" in computed and "verdict" in computed
    assert computed.count("<tr") >= 23, "the computed table needs a header and one row per claim"
    # every claim gets a verdict, measured or not
    assert sum(computed.count(v) for v in ("not yet measured", "reproduced", "inconclusive", "qualitative")) >= 22
    # the page opens with the compact verdicts, the six Fig. 3 panels and the aggregate view; the details are collapsed
    heads = [computed.find(f"</span>{h}<a") for h in ("Verdicts", "Fig. 3 at a glance", "The aggregate view across settings", "Details")]
    assert -1 not in heads and heads == sorted(heads), heads
    assert "<th>effect</th>" in computed and "<th>budget</th>" in computed
    assert "<th>iqm</th>" in computed and "<th>probability</th>" in computed
    assert "hide-output" in computed  # the per-claim tables sit behind a toggle


def test_equations_are_numbered_and_name_their_code(book):
    page = (book["html"] / "book" / "intention_sharing.html").read_text(encoding="utf-8")
    for k in range(1, 14):
        assert f'id="equation-is-eq{k}"' in page, f"paper eq. {k} has no numbered equation"
    for name in (
        "is_core.schemes.intention_sharing.imagine_trajectory",
        "is_core.schemes.intention_sharing.attention_message",
        "is_core.maddpg.critic_loss",
        "is_core.maddpg.actor_loss",
        "is_core.schemes.intention_sharing.action_predictor_loss",
        "is_core.schemes.intention_sharing.observation_predictor_loss",
    ):
        assert name in page, f"{name} is not named on the intention sharing page"
    assert 'class="math notranslate nohighlight"' in page


def test_mathjax_is_bundled_and_loaded_locally(book):
    html = book["html"]
    local = html / "_static" / "mathjax" / "tex-chtml.js"
    assert local.is_file(), "no bundled MathJax in _static/mathjax"
    page = html / "book" / "intention_sharing.html"
    srcs = [a.get("src") or "" for tag, a in _tags(page) if tag == "script"]
    mathjax = [s for s in srcs if "mathjax" in s.lower()]
    assert mathjax and all(not s.startswith(("http:", "https:", "//")) for s in mathjax), mathjax
    assert all((page.parent / s.split("?")[0]).resolve() == local.resolve() for s in mathjax), mathjax


def test_no_resource_is_loaded_from_another_site(book):
    offenders = []
    for page in _pages(book["html"]):
        for tag, attrs in _tags(page):
            if tag not in ("script", "link", "img", "iframe", "source", "video", "audio", "embed", "object"):
                continue
            for key in ("src", "href", "data", "srcset"):
                value = (attrs.get(key) or "").strip()
                if re.match(r"^(https?:)?//", value, re.I):
                    offenders.append(f"{page.relative_to(book['html'])}: <{tag} {key}={value}>")
    assert not offenders, "\n".join(offenders[:20])


def test_no_page_mentions_a_cdn(book):
    for page in _pages(book["html"]):
        text = page.read_text(encoding="utf-8")
        for host in ("unpkg.com", "cdn.jsdelivr.net", "cdnjs.cloudflare.com", "fonts.googleapis.com", "googletagmanager"):
            assert host not in text, f"{page.name} mentions {host}"


# ------------------------------------------------------------------------------ a real browser
def _need_chromium():
    if not CHROMIUM.exists():
        if IN_CI:
            pytest.fail("CI is set but /usr/bin/chromium is missing: .ci/run must install Debian's chromium")
        pytest.skip("/usr/bin/chromium is not installed (apt-get install -y chromium)")


def _chromium(url: str, tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [
        str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--disable-dev-shm-usage", "--hide-scrollbars", f"--user-data-dir={tmp_path / 'profile'}",
        "--window-size=1200,1600", "--virtual-time-budget=10000", *args, url,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _screenshot_is_not_blank(png: Path) -> None:
    import numpy as np
    from matplotlib import image

    pixels = image.imread(str(png))[..., :3]
    assert pixels.shape[0] >= 1000 and pixels.shape[1] >= 1000, pixels.shape
    assert float(pixels.std()) > 0.05, f"{png.name} looks blank (pixel std {pixels.std():.4f})"
    dark = float((pixels.mean(axis=-1) < 0.5).mean())
    assert dark > 0.005, f"{png.name}: almost no dark pixels ({dark:.4%}); is the text drawn?"


@pytest.mark.parametrize("page", ["index.html", "book/executed/environments.html"])
def test_chromium_renders_the_page(book, tmp_path, page):
    _need_chromium()
    url = (book["html"] / page).as_uri()
    png = tmp_path / "shot.png"
    shot = _chromium(url, tmp_path, f"--screenshot={png}")
    assert png.is_file(), f"no screenshot of {page}:\n{shot.stderr[-3000:]}"
    _screenshot_is_not_blank(png)

    dom = _chromium(url, tmp_path, "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-3000:]
    assert "<mjx-container" in dom.stdout, f"MathJax did not render the math of {page}"
    if "executed" in page:
        assert re.search(r'<img[^>]+src="[^"]*_images/[^"]+\.png"', dom.stdout), "the figure <img> is missing"
