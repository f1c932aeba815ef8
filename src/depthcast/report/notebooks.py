"""Execute a jupytext ``py:percent`` notebook with papermill into ``results/<name>/``.

The executed ``.ipynb`` and its ``.html`` appear only when every cell succeeded (written in a
temporary folder, then moved), and carry no timestamps, so reruns give the same files. The
``.ipynb`` keeps the code; the ``.html`` is the report: prose, tables and figures, no code cells,
and the run's parameters once.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from depthcast.errors import UserError
from depthcast.layout import RESULTS

KERNEL = "depthcast"  # registered inside the venv by `python -m depthcast kernel` (make venv)
NOTEBOOKS = Path("notebooks")


class NotebookError(UserError, RuntimeError):
    """A notebook that could not be executed; the message is one line."""


def _strip_volatile(nb) -> None:
    """Drop run-time stamps (papermill and nbclient timings, temp paths) from ``nb`` in place,
    and number the cells (nbformat gives them random ids)."""
    pm = nb.metadata.get("papermill", {})
    nb.metadata["papermill"] = {k: v for k, v in pm.items() if k in ("parameters", "default_parameters")}
    for i, cell in enumerate(nb.cells):
        cell.id = f"cell-{i}"
        cell.metadata.pop("papermill", None)
        cell.metadata.pop("execution", None)


PARAMETER_TAGS = ("parameters", "injected-parameters")  # the notebook's defaults; papermill's values


def report_html(nb) -> str:
    """The reader's HTML of an executed notebook: no code inputs or prompts, no stderr streams
    (warnings name temporary paths that change every run; the ``.ipynb`` keeps them), and the
    parameters cell with papermill's injected copy replaced by one note of the values the run used."""
    import copy

    import nbformat
    from nbconvert import HTMLExporter

    report = copy.deepcopy(nb)
    tagged = [c for c in report.cells if set(c.metadata.get("tags", [])) & set(PARAMETER_TAGS)]
    if tagged:
        used = next((c for c in tagged if "injected-parameters" in c.metadata.get("tags", [])), tagged[0])
        values = "\n".join(f"- `{line}`" for line in used.source.splitlines()  # out_root: the staging folder
                           if line.strip() and not line.startswith(("#", "out_root")))
        note = nbformat.v4.new_markdown_cell(f"**Parameters of this run**\n\n{values}", id="parameters")
        first = report.cells.index(tagged[0])
        report.cells = [c for c in report.cells if all(c is not t for t in tagged)]
        report.cells.insert(first, note)
    for cell in report.cells:
        if cell.cell_type == "code":
            cell.outputs = [o for o in cell.outputs if not (o.output_type == "stream" and o.name == "stderr")]
    exporter = HTMLExporter(exclude_input=True, exclude_input_prompt=True, exclude_output_prompt=True)
    return exporter.from_notebook_node(report)[0]


def declared_parameters(name: str, notebooks: Path = NOTEBOOKS) -> set[str]:
    """Names assigned in the ``parameters`` cell of ``notebooks/<name>.py``."""
    import ast

    import jupytext

    src = notebooks / f"{name}.py"
    if not src.is_file():
        raise NotebookError(f"{src}: notebook source not found")
    for cell in jupytext.read(src).cells:
        if "parameters" in cell.metadata.get("tags", []):
            tree = ast.parse(cell.source)
            return {t.id for node in tree.body if isinstance(node, ast.Assign)
                    for t in node.targets if isinstance(t, ast.Name)}
    raise NotebookError(f"{src}: no cell tagged 'parameters'")


def execute(name: str, parameters: dict | None = None, notebooks: Path = NOTEBOOKS, results: Path = RESULTS) -> list[Path]:
    """Run ``notebooks/<name>.py``; publish its notebook, HTML, tables and figures in ``results/<name>/``.

    The notebook writes its tables and figures under its ``out_root`` parameter, which points at
    a staging folder (fixed name, so the executed notebook is the same on every run); everything
    is moved into ``results/<name>/`` only when every cell succeeded.
    """
    import jupytext
    import nbformat
    import papermill
    from jupyter_client.kernelspec import NoSuchKernel

    src = notebooks / f"{name}.py"
    declared = declared_parameters(name, notebooks)
    if "out_root" not in declared:
        raise NotebookError(f"{src}: the parameters cell must define out_root (where tables and figures go)")
    unknown = set(parameters or {}) - declared
    if unknown:
        raise NotebookError(f"{src}: no parameter named {', '.join(sorted(unknown))} in its parameters cell")
    staging = results / f".staging-{name}"
    shutil.rmtree(staging, ignore_errors=True)  # left by a killed run
    (staging / name).mkdir(parents=True)
    try:
        jupytext.write(jupytext.read(src), staging / "source.ipynb")
        executed = staging / name / f"{name}.ipynb"
        try:
            papermill.execute_notebook(
                str(staging / "source.ipynb"), str(executed), parameters={**(parameters or {}), "out_root": str(staging)},
                kernel_name=KERNEL, language="python", cwd=os.getcwd(), progress_bar=True,
            )
        except NoSuchKernel:
            raise NotebookError(
                f"Jupyter kernel '{KERNEL}' not found: run `make venv` or `python -m depthcast kernel`"
            ) from None
        except papermill.PapermillExecutionError as err:
            evalue = (str(err.evalue).strip().splitlines() or [""])[0]
            raise NotebookError(f"{src}: cell {err.exec_count} raised {err.ename}: {evalue}") from None
        nb = nbformat.read(executed, as_version=4)
        _strip_volatile(nb)
        nbformat.write(nb, executed)
        (staging / name / f"{name}.html").write_text(report_html(nb), encoding="utf-8")
        return _publish(staging / name, results / name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _publish(staged: Path, out_dir: Path) -> list[Path]:
    """Move each staged file or folder over its counterpart in ``out_dir`` (folders replaced whole,
    so a figure the notebook no longer draws does not linger)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    published = []
    for entry in sorted(staged.iterdir()):
        target = out_dir / entry.name
        if target.is_dir():
            shutil.rmtree(target)
        entry.replace(target)
        published.append(target)
    return published


def register_kernel() -> str:
    """Register this interpreter as the ``depthcast`` kernel inside its own prefix (the venv)."""
    import sys

    from ipykernel.kernelspec import install

    return install(kernel_name=KERNEL, display_name=f"Python ({KERNEL})", prefix=sys.prefix)
