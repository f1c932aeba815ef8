"""Tables named after their thesis label, measured rows beside the thesis's reported ones."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from depthcast.io import atomic_write_text, write_csv
from depthcast.layout import RESULTS

REFERENCE = Path("data/reference")
SOURCE = "source"  # the column saying where a row comes from
MEASURED = "measured here"
THESIS = "thesis (reported)"


def label_to_name(label: str) -> str:
    """``tab:staticVSdynamic`` → ``tab_staticVSdynamic`` (the file stem of that artefact)."""
    return label.replace(":", "_").replace("/", "_")


def load_reference(chapter: str, label: str, root: Path = REFERENCE) -> pd.DataFrame:
    """The thesis's reported rows of ``label``, kept as data under ``data/reference/<chapter>/``."""
    path = root / chapter / f"{label_to_name(label)}.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no reference rows for {label}")
    return pd.read_csv(path, keep_default_na=False)


def with_sources(measured: pd.DataFrame, reference: pd.DataFrame | None) -> pd.DataFrame:
    """Stack measured and reported rows under the same columns, with a ``source`` column."""
    parts = [measured.assign(**{SOURCE: MEASURED})]
    if reference is not None:
        parts.append(reference.assign(**{SOURCE: THESIS}))
    df = pd.concat(parts, ignore_index=True)
    return df[[SOURCE, *[c for c in df.columns if c != SOURCE]]]


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


# Unicode the tables' prose uses, spelled so that plain pdflatex compiles the .tex too.
_LATEX_UNICODE = {"→": r"$\rightarrow$", "±": r"$\pm$", "−": "-", "–": "--", "—": "---", "…": r"\ldots{}",
                  "δ": r"$\delta$", "×": r"$\times$", "≤": r"$\leq$", "≥": r"$\geq$", "²": r"$^2$", "³": r"$^3$"}


def _latex_plain(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch) or _LATEX_UNICODE.get(ch, ch) for ch in text)


def latex_text(text: str) -> str:
    """Escape LaTeX's special characters outside ``$...$``; formulas inside pass through."""
    parts = text.split("$")
    if len(parts) % 2 == 0:  # unbalanced dollars: all of it is text
        return r"\$".join(_latex_plain(p) for p in parts)
    for i in range(0, len(parts), 2):
        parts[i] = _latex_plain(parts[i])
    return "$".join(parts)


def write_table(df: pd.DataFrame, chapter: str, label: str, caption: str = "",
                root: Path = RESULTS, float_format: str = "{:.4g}") -> dict[str, Path]:
    """Write ``results/<chapter>/tables/<label>.{csv,md,tex}``; returns the paths. The CSV holds the
    values (round-trip exact, ``depthcast.io.write_csv``); Markdown and LaTeX show them by ``float_format``."""
    out = root / chapter / "tables"
    out.mkdir(parents=True, exist_ok=True)
    stem = out / label_to_name(label)
    paths = {"csv": stem.with_suffix(".csv"), "md": stem.with_suffix(".md"), "tex": stem.with_suffix(".tex")}
    write_csv(paths["csv"], df)
    shown = df.apply(lambda col: col.map(lambda v: float_format.format(v) if isinstance(v, float) else v))
    # a bare "|" (as in |d - d̂|) would end a Markdown cell
    md_cells = shown.apply(lambda col: col.map(lambda v: v.replace("|", "\\|") if isinstance(v, str) else v))
    md = md_cells.to_markdown(index=False)
    atomic_write_text(paths["md"], (f"**{label}** — {caption}\n\n" if caption else "") + md + "\n")
    tex_cells = shown.apply(lambda col: col.map(lambda v: latex_text(v) if isinstance(v, str) else v))
    tex_cells.columns = [latex_text(str(c)) for c in shown.columns]
    tex = tex_cells.to_latex(index=False, escape=False, caption=latex_text(caption) or None, label=label)
    atomic_write_text(paths["tex"], tex)
    return paths
