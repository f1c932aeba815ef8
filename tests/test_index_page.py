"""results/index.html: every claim row links its evidence, every link resolves, a browser loads every figure."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from depthcast import index_page
from depthcast.errors import UserError

ROOT = Path(__file__).resolve().parents[1]


def _fake_results(root: Path, claims=None) -> Path:
    """A results folder with the claims of the ledger, one notebook with a figure and a table, one timing."""
    results = root / "results"
    claims = claims or {cid: {"chapter": cid[1], "statement": f"claim {cid}", "verdict": "inconclusive",
                              "effect": 0.012, "interval": [-0.001, 0.025]} for cid in index_page.CLAIM_ARTEFACTS}
    results.mkdir(parents=True)
    (results / "claims.json").write_text(json.dumps(claims))
    ch4 = results / "ch4"
    (ch4 / "figures").mkdir(parents=True)
    (ch4 / "tables").mkdir()
    cv2.imwrite(str(ch4 / "figures/fig_qualitative_2.png"), np.full((8, 12, 3), 200, np.uint8))
    (ch4 / "tables/tab_ablations.csv").write_text("model,abs_rel\nA1,0.3\n")
    (ch4 / "tables/tab_ch4_paired.csv").write_text("pair,effect\nA5-A6,0.01\n")
    (ch4 / "ch4.html").write_text(
        '<html><body><h1 id="Chapter-4">Chapter 4</h1>'
        '<h2 id="tab:ablations-%E2%80%94-what-each-part-contributes">tab:ablations — what each part contributes'
        '<a class="anchor-link" href="#tab:ablations">¶</a></h2>'
        "<h2 id=\"fig:qualitative_2-—-depth\">fig:qualitative_2 — depth</h2>"
        "<h2 id=\"Paired-differences-behind-the-chapter's-claims\">Paired differences</h2></body></html>",
        encoding="utf-8")
    (results / "bench").mkdir()
    (results / "bench/stage_times_ch4.json").write_text(json.dumps(
        {"stages": {"train_ch4_monodepth2": {"minutes": 18.8, "date": "2026-12-21 07:00"}}}))
    return results


def _links(page: Path) -> list[str]:
    return re.findall(r'(?:href|src)="([^"]*)"', page.read_text(encoding="utf-8"))


def test_label_of_file_names():
    assert index_page.label_of(Path("fig_qualitative_2.png")) == "fig:qualitative_2"
    assert index_page.label_of(Path("tab_depth-accuracy.csv")) == "tab:depth-accuracy"
    assert index_page.label_of(Path("tab_results-1.csv")) == "tab:results-1"
    assert index_page.label_of(Path("claims_ledger.csv")) == "claims:ledger"


def test_sections_find_the_labels_a_heading_names(tmp_path):
    page = _fake_results(tmp_path) / "ch4/ch4.html"
    heads = index_page.sections(page)
    assert [s.labels for s in heads] == [(), ("tab:ablations",), ("fig:qualitative_2",), ()]
    assert heads[1].text == "tab:ablations — what each part contributes"   # the pilcrow link dropped
    assert heads[1].anchor == "tab:ablations-%E2%80%94-what-each-part-contributes"


def test_the_page_links_each_claim_to_its_artefact_and_every_link_resolves(tmp_path):
    results = _fake_results(tmp_path)
    (tmp_path / "data/reference").mkdir(parents=True)
    (tmp_path / "data/reference/thesis_labels.txt").write_text("tab:ablations\nfig:qualitative_2\n")
    page = index_page.write(results, tmp_path / "data/reference/thesis_labels.txt")
    assert page == results / "index.html" and not (results / "index.html.tmp").exists()
    text = page.read_text(encoding="utf-8")
    assert index_page.broken_links(page) == []
    links = _links(page)
    # C4.1 rests on tab:ablations: its CSV and the notebook section that names it
    row = next(r for r in text.split("<tr>") if r.startswith("<td>C4.1</td>"))
    assert 'href="ch4/tables/tab_ablations.csv"' in row
    assert "ch4/ch4.html#tab:ablations-%E2%80%94-what-each-part-contributes" in row
    assert "+0.012 [-0.001, +0.025]" in row and 'class="maybe"' in row
    # an artefact the notebooks did not render says so instead of linking nowhere
    assert "<code>tab:depth-accuracy</code> (not rendered yet)" in text
    # every table and figure of the notebook is listed, thesis labels marked, project ones too
    assert "ch4/figures/fig_qualitative_2.png" in links and "ch4/tables/tab_ch4_paired.csv" in links
    assert text.count("<small>thesis</small>") == 2 and text.count("<small>added here</small>") == 1
    # the apostrophe of a heading id survives escaping
    assert index_page.broken_links(page) == [] and "18.80" in text
    assert "Not rendered yet: data, background, ch3, ch3_adapter, ch5, ch6, claims" in text
    assert "<details><summary>claim C4.1</summary>" not in text   # no measured parts: no fold
    assert 'href="#claims"' in text and 'id="claims"' in text


def test_a_dead_link_is_found_and_refused(tmp_path):
    results = _fake_results(tmp_path)
    page = index_page.write(results)
    good = page.read_text(encoding="utf-8")
    page.write_text(good.replace("ch4/tables/tab_ablations.csv", "ch4/tables/tab_gone.csv"), encoding="utf-8")
    assert "ch4/tables/tab_gone.csv" in index_page.broken_links(page)
    page.write_text(good.replace("#tab:ablations-%E2%80%94", "#tab:nowhere-%E2%80%94"), encoding="utf-8")
    assert any("#tab:nowhere" in link for link in index_page.broken_links(page))
    page.write_text(good.replace('href="#times"', 'href="#nowhere"'), encoding="utf-8")   # within the page
    assert index_page.broken_links(page) == ["#nowhere"]
    page.write_text(good.replace("ch4/tables/tab_ablations.csv", "https://example.org/x.csv"), encoding="utf-8")
    assert "https://example.org/x.csv" in index_page.broken_links(page)


def test_a_claim_without_an_artefact_is_an_error_naming_it(tmp_path):
    claims = {"C9.9": {"chapter": "ch9", "statement": "new", "verdict": "not measured yet"}}
    results = _fake_results(tmp_path, claims)
    with pytest.raises(UserError, match=r"C9\.9"):
        index_page.write(results)
    assert not (results / "index.html").exists()
    shutil.rmtree(results)
    with pytest.raises(UserError, match="claims.json: not found"):
        index_page.write(results)


def test_every_claim_of_the_committed_ledger_has_an_artefact_that_exists():
    claims = json.loads((ROOT / "results/claims.json").read_text())
    assert set(claims) == set(index_page.CLAIM_ARTEFACTS)
    published = {index_page.label_of(p) for p in ROOT.glob("results/*/*/*") if p.suffix in (".csv", ".png")}
    for cid, labels in index_page.CLAIM_ARTEFACTS.items():
        assert set(labels) <= published, cid


def test_the_committed_page_has_no_dead_link():
    assert index_page.broken_links(ROOT / "results/index.html") == []


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _rendered_dom(page: Path) -> str:
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files",
         "--virtual-time-budget=10000", "--dump-dom", page.resolve().as_uri()],
        capture_output=True, text=True, timeout=120)   # hang guard: a render takes a few seconds
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)")
def test_a_browser_loads_every_figure_and_reports_a_missing_one(tmp_path):
    results = _fake_results(tmp_path)
    page = index_page.write(results)
    body = re.search(r"<body[^>]*>", _rendered_dom(page)).group(0)
    assert 'data-images-loaded="1"' in body and 'data-images-broken="0"' in body
    (results / "ch4/figures/fig_qualitative_2.png").write_bytes(b"not a png")
    dom = _rendered_dom(page)
    assert 'data-images-broken="1"' in re.search(r"<body[^>]*>", dom).group(0)
    assert "1 figure(s) did not load: ch4/figures/fig_qualitative_2.png" in dom


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)")
def test_a_browser_loads_every_figure_of_the_committed_page():
    page = ROOT / "results/index.html"
    n_figures = len(re.findall(r"<img ", page.read_text(encoding="utf-8")))
    body = re.search(r"<body[^>]*>", _rendered_dom(page)).group(0)
    assert f'data-images-loaded="{n_figures}"' in body and 'data-images-broken="0"' in body and n_figures > 30
