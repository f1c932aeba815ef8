"""``results/index.html``: the page a reader starts from.

It is rendered from what the pipeline wrote, never typed: the claims ledger
(``results/claims.json``) as a table whose rows link the table or figure each claim rests on and
the notebook section that shows it; then every notebook's tables and figures, under their
labels (``fig_qualitative_2.png`` is ``fig:qualitative_2``; labels the thesis itself carries,
listed in ``data/reference/thesis_labels.txt``, are marked as such); then the measured run time
of each stage (``results/bench/stage_times_*.json``, as they are when the page is rendered: every
stage rewrites them, so they are not the stage's dependency; ``results/bench/smoke_pipeline.json``).

Every link is relative, so the page works from a clone, a zip or a web server alike. A small
script counts the figures that failed to load and says so on the page (the browser test reads
the count from ``<body data-images-broken>``).
"""

from __future__ import annotations

import html
import json
import re
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import quote, unquote

from depthcast.errors import UserError
from depthcast.io import atomic_write_text
from depthcast.layout import RESULTS, bench_dir, claims_path, index_path

THESIS_LABELS = Path("data/reference/thesis_labels.txt")

# The notebooks in reading order: results/<name>/<name>.html.
NOTEBOOKS = ("data", "background", "ch3", "ch3_adapter", "ch4", "ch5", "ch6", "claims")

# The table or figure each claim of the ledger rests on (DESIGN §7 → §6). A claim missing here is
# an error, so a new claim cannot appear on the page without its evidence.
CLAIM_ARTEFACTS: dict[str, tuple[str, ...]] = {
    "C3.1": ("fig:dist", "fig:pipeline"),
    "C3.2": ("tab:Depth_stat",),
    "C3.3": ("fig:mIoU",),
    "C3.4": ("tab:biggan_table",),
    "C3.5": ("tab:seg_table",),
    "C3.6": ("fig:collapse",),
    "C3.7": ("tab:results_adaptation",),
    "C3.8": ("tab:high_resolution",),
    "C4.1": ("tab:ablations",),
    "C4.2": ("tab:staticVSdynamic",),
    "C4.3": ("tab:ablations",),
    "C4.4": ("tab:ablations",),
    "C4.5": ("tab:staticVSdynamic",),
    "C5.1": ("tab:depth-accuracy",),
    "C5.2": ("tab:ablation",),
    "C5.3": ("tab:depth-accuracy", "tab:distance_filtred"),
    "C5.4": ("tab:pose",),
    "C5.5": ("tab:distance_filtred",),
    "C6.1": ("tab:results-1",),
    "C6.2": ("tab:results-1",),
    "C6.3": ("tab:stdepth_staticVSdynamic",),
    "C6.4": ("fig:generalization_study",),
    "C6.5": ("fig:ablations-chap6",),
}

VERDICT_CLASS = {"reproduced": "ok", "not reproduced": "no", "inconclusive": "maybe", "not measured yet": "none"}


@dataclass(frozen=True)
class Section:
    """A heading of an executed notebook's HTML: its anchor, its text and the labels it names."""

    anchor: str
    text: str
    labels: tuple[str, ...]


@dataclass(frozen=True)
class Artefact:
    """One table or figure file of a notebook, by label."""

    label: str
    kind: str            # "figure" | "table"
    path: Path           # relative to the results folder
    section: Section | None


_LABEL = re.compile(r"(?<![\w:])((?:fig|tab):[A-Za-z0-9_\-]+)")


class _Headings(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.found: list[tuple[str, str]] = []
        self._open: tuple[str, list[str]] | None = None

    def handle_starttag(self, tag, attrs):
        if tag in ("h1", "h2", "h3") and self._open is None:
            self._open = (dict(attrs).get("id") or "", [])

    def handle_data(self, data):
        if self._open is not None:
            self._open[1].append(data)

    def handle_endtag(self, tag):
        if tag in ("h1", "h2", "h3") and self._open is not None:
            anchor, parts = self._open
            self.found.append((anchor, "".join(parts).replace("¶", "").strip()))
            self._open = None


def sections(notebook_html: Path) -> list[Section]:
    """The headings (h1–h3) of an executed notebook, with the thesis labels each names."""
    parser = _Headings()
    parser.feed(notebook_html.read_text(encoding="utf-8"))
    return [Section(anchor, text, tuple(_LABEL.findall(text))) for anchor, text in parser.found if anchor]


def label_of(path: Path) -> str:
    """``fig_qualitative_2.png`` → ``fig:qualitative_2``; ``claims_ledger.csv`` → ``claims:ledger``."""
    prefix, _, rest = path.stem.partition("_")
    return f"{prefix}:{rest}" if rest else path.stem


def artefacts(results: Path, notebook: str, heads: list[Section]) -> list[Artefact]:
    """Every figure (PNG) and table (CSV) a notebook published, with the section that names its label."""
    out = []
    for kind, folder, suffix in (("table", "tables", ".csv"), ("figure", "figures", ".png")):
        for path in sorted((results / notebook / folder).glob(f"*{suffix}")):
            label = label_of(path)
            section = next((s for s in heads if label in s.labels), None)
            out.append(Artefact(label, kind, path.relative_to(results), section))
    return out


def stage_times(bench: Path) -> list[tuple[str, str, float, str]]:
    """(file, stage, minutes, date) from the stage-time benchmarks, slowest first within each file."""
    rows = []
    for path in sorted(bench.glob("stage_times_*.json")):
        record = json.loads(path.read_text())
        stages = sorted(record.get("stages", {}).items(), key=lambda kv: -kv[1]["minutes"])
        rows += [(path.name, name, v["minutes"], v.get("date", "")) for name, v in stages]
    for smoke in (bench / "smoke_pipeline.json", bench / "smoke_pipeline_stage_server.json"):
        if smoke.is_file():
            record = json.loads(smoke.read_text())
            how = ", through the stage server" if record.get("stage_server") else ""
            rows.append((smoke.name, f"whole smoke pipeline ({record['n_stages']} stages{how})",
                         record["total_minutes"], record.get("date", "")))
    return rows


def _href(path: Path, anchor: str = "") -> str:
    """A relative link, escaped for an attribute (nbconvert's heading ids arrive percent-encoded)."""
    return html.escape(quote(path.as_posix()) + (f"#{anchor}" if anchor else ""), quote=True)


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _effect(claim: dict) -> str:
    if claim.get("effect") is None:
        return "—"
    text = f"{claim['effect']:+.3g}"
    if claim.get("interval"):
        lo, hi = claim["interval"]
        text += f" [{lo:+.3g}, {hi:+.3g}]"
    return text


def _statement(claim: dict) -> str:
    """The claim, with the ledger's measured parts folded underneath (the headline is the deciding part)."""
    parts = [p.strip() for p in claim.get("detail", "").split(" | ") if p.strip()]
    if not parts:
        return _e(claim["statement"])
    items = "".join(f"<li>{_e(p)}</li>" for p in parts)
    return f"<details><summary>{_e(claim['statement'])}</summary><ul>{items}</ul></details>"


def render(results: Path = RESULTS, thesis_labels: Path = THESIS_LABELS) -> str:
    """The page as HTML text (links relative to ``results/``)."""
    claims_file = claims_path(results)
    if not claims_file.is_file():
        raise UserError(f"{claims_file}: not found (run the claims stage first)")
    claims = json.loads(claims_file.read_text(encoding="utf-8"))
    unmapped = sorted(set(claims) - set(CLAIM_ARTEFACTS))
    if unmapped:
        raise UserError(f"claims without an artefact in index_page.CLAIM_ARTEFACTS: {', '.join(unmapped)}")
    in_thesis = set(thesis_labels.read_text(encoding="utf-8").split()) if thesis_labels.is_file() else set()

    notebooks: dict[str, tuple[Path, list[Section], list[Artefact]]] = {}
    for name in NOTEBOOKS:
        page = results / name / f"{name}.html"
        if page.is_file():
            heads = sections(page)
            notebooks[name] = (page.relative_to(results), heads, artefacts(results, name, heads))
    by_label = {a.label: (name, a) for name, (_, _, arts) in notebooks.items() for a in arts}

    def artefact_link(label: str) -> str:
        if label not in by_label:
            return f"<code>{_e(label)}</code> (not rendered yet)"
        name, art = by_label[label]
        page = notebooks[name][0]
        where = f' · <a href="{_href(page, art.section.anchor)}">{_e(name)} notebook</a>' if art.section else ""
        return f'<a href="{_href(art.path)}"><code>{_e(label)}</code></a>{where}'

    counts: dict[str, int] = {}
    for c in claims.values():
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    parts = [_HEAD, "<h1>depthcast: the thesis, reproduced</h1>",
             '<p><a href="#claims">claims</a> · <a href="#notebooks">tables and figures</a> · '
             '<a href="#times">run times</a></p>',
             "<p>Every number on this page and behind its links was measured by <code>dvc repro</code> on the "
             "synthetic driving world (or on the real datasets where a user has them). Tables show measured rows "
             "beside the thesis's reported rows, always labelled.</p>",
             f"<h2 id=\"claims\">Claims ledger</h2><p>{len(claims)} claims: "
             + ", ".join(f"{n} {_e(v)}" for v, n in sorted(counts.items()))
             + (f' (<a href="{_href(notebooks["claims"][0])}">the ledger notebook</a>)' if "claims" in notebooks else "")
             + "</p>",
             "<table><tr><th>claim</th><th>verdict</th><th>effect [95 % interval]</th><th>statement</th>"
             "<th>rests on</th></tr>"]
    for cid, c in claims.items():
        links = "<br>".join(artefact_link(label) for label in CLAIM_ARTEFACTS[cid])
        parts.append(f"<tr><td>{_e(cid)}</td><td class=\"{VERDICT_CLASS.get(c['verdict'], 'none')}\">"
                     f"{_e(c['verdict'])}</td><td>{_e(_effect(c))}</td><td>{_statement(c)}</td>"
                     f"<td>{links}</td></tr>")
    parts.append("</table>")

    parts.append('<h2 id="notebooks">Tables and figures by notebook</h2>')
    missing = [n for n in NOTEBOOKS if n not in notebooks]
    if missing:
        parts.append(f"<p class=\"warn\">Not rendered yet: {_e(', '.join(missing))}.</p>")
    for name, (page, heads, arts) in notebooks.items():
        title = heads[0].text if heads else name
        parts.append(f'<h3 id="nb-{_e(name)}"><a href="{_href(page)}">{_e(title)}</a></h3>')
        if not arts:
            continue
        parts.append("<table><tr><th>label</th><th></th><th>file</th><th>section</th></tr>")
        for art in arts:
            mark = "thesis" if art.label in in_thesis else "added here"
            thumb = (f'<a href="{_href(art.path)}"><img src="{_href(art.path)}" alt="{_e(art.label)}" '
                     f'loading="lazy"></a>' if art.kind == "figure" else
                     f'<a href="{_href(art.path)}">CSV</a>')
            section = (f'<a href="{_href(page, art.section.anchor)}">{_e(art.section.text)}</a>'
                       if art.section else "—")
            parts.append(f"<tr><td><code>{_e(art.label)}</code><br><small>{mark}</small></td><td>{thumb}</td>"
                         f"<td><a href=\"{_href(art.path)}\">{_e(art.path.as_posix())}</a></td><td>{section}</td></tr>")
        parts.append("</table>")

    times = stage_times(bench_dir(results))
    parts.append('<h2 id="times">Run time per stage</h2>')
    if times:
        parts.append("<p>Wall-clock minutes each stage recorded the last time <code>dvc repro</code> ran it "
                     "(<code>src/depthcast/stage_times.py</code>; the machine is named in each file), and the whole "
                     "smoke pipeline timed by <code>benchmarks/smoke_pipeline.py</code>.</p>")
        parts.append("<table><tr><th>file</th><th>stage</th><th>minutes</th><th>measured (UTC)</th></tr>")
        for file, stage, minutes, date in times:
            parts.append(f'<tr><td><a href="{_href(Path("bench") / file)}">{_e(file)}</a></td><td>{_e(stage)}</td>'
                         f"<td class=\"num\">{minutes:.2f}</td><td>{_e(date)}</td></tr>")
        parts.append("</table>")
    else:
        parts.append("<p>No stage times measured yet.</p>")
    parts.append(_FOOT)
    return "\n".join(parts) + "\n"


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(a["id"])
        for key in ("href", "src"):
            if a.get(key):
                self.links.append(a[key])


def _parse_links(text: str) -> _Links:
    parser = _Links()
    parser.feed(text)
    return parser


def broken_links(page: Path) -> list[str]:
    """The ``href`` / ``src`` values of ``page`` that name no file, or an anchor its target lacks."""
    return _broken_links(page.read_text(encoding="utf-8"), page.parent)


def _broken_links(text: str, folder: Path) -> list[str]:
    """:func:`broken_links` of a page's ``text`` whose relative links start from ``folder``."""
    parser, targets, broken = _parse_links(text), {}, []
    for link in parser.links:
        if re.match(r"^[a-z]+:", link):          # no external links: nothing here may reach the network
            broken.append(link)
            continue
        path, _, anchor = link.partition("#")
        if not path:                              # a link within the page itself
            if anchor not in parser.ids:
                broken.append(link)
            continue
        target = (folder / unquote(path)).resolve()
        if not target.is_file():
            broken.append(link)
        elif anchor:
            if target not in targets:
                targets[target] = (_parse_links(target.read_text(encoding="utf-8")).ids
                                   if target.suffix == ".html" else set())
            if anchor not in targets[target] and unquote(anchor) not in targets[target]:
                broken.append(link)
    return broken


def write(results: Path = RESULTS, thesis_labels: Path = THESIS_LABELS) -> Path:
    """Render the page into ``results/index.html`` (atomically); refuse one with a dead link."""
    text = render(results, thesis_labels)
    broken = _broken_links(text, results)
    if broken:
        raise UserError(f"{results / 'index.html'}: {len(broken)} links resolve to nothing, e.g. {broken[0]}")
    return atomic_write_text(index_path(results), text)


_HEAD = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>depthcast — start here</title>
<style>
body { font-family: system-ui, sans-serif; max-width: 76em; margin: 2em auto; padding: 0 1em; line-height: 1.4; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.ok { background: #d8f0d8; } td.no { background: #f6d6d6; } td.maybe { background: #f4ecc8; }
td.none { background: #eee; }
img { max-width: 14em; max-height: 9em; }
summary { cursor: pointer; } details ul { margin: 0.3em 0; padding-left: 1.2em; font-size: 0.9em; }
.warn { background: #f6d6d6; padding: 0.5em; }
</style></head>
<body data-images-loaded="0" data-images-broken="0">
<p id="broken" class="warn" hidden></p>"""

# Counts the figures once the page has loaded (lazy images are forced to load first), so a reader
# sees a missing file at once and the browser test can read the count.
_FOOT = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  imgs.forEach(function (img) { img.loading = "eager"; });
  Promise.all(imgs.map(function (img) {
    return img.complete ? Promise.resolve() : new Promise(function (done) {
      img.addEventListener("load", done); img.addEventListener("error", done); });
  })).then(function () {
    var broken = imgs.filter(function (img) { return !img.naturalWidth; });
    document.body.dataset.imagesLoaded = String(imgs.length - broken.length);
    document.body.dataset.imagesBroken = String(broken.length);
    if (broken.length) {
      var note = document.getElementById("broken");
      note.textContent = broken.length + " figure(s) did not load: " +
        broken.map(function (img) { return img.getAttribute("src"); }).join(", ");
      note.hidden = false;
    }
  });
});
</script>
</body></html>"""
