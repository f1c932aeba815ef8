"""Execute a jupytext ``py:percent`` notebook with papermill into ``results/<name>/``.

The executed ``.ipynb`` and its ``.html`` appear only when every cell succeeded (written in a
temporary folder, then moved), and carry no timestamps, so reruns give the same files.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

KERNEL = "depthcast"  # registered inside the venv by `python -m depthcast kernel` (make venv)
NOTEBOOKS = Path("notebooks")
RESULTS = Path("results")


class NotebookError(RuntimeError):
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


def execute(name: str, parameters: dict | None = None, notebooks: Path = NOTEBOOKS, results: Path = RESULTS) -> list[Path]:
    import jupytext
    import nbformat
    import papermill
    from jupyter_client.kernelspec import NoSuchKernel
    from nbconvert import HTMLExporter

    src = notebooks / f"{name}.py"
    if not src.is_file():
        raise NotebookError(f"{src}: notebook source not found")
    out_dir = results / name
    out_dir.mkdir(parents=True, exist_ok=True)
    targets = [out_dir / f"{name}.ipynb", out_dir / f"{name}.html"]
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=".run-") as tmp:
        tmp = Path(tmp)
        jupytext.write(jupytext.read(src), tmp / "source.ipynb")
        executed = tmp / targets[0].name
        try:
            papermill.execute_notebook(
                str(tmp / "source.ipynb"), str(executed), parameters=parameters or {},
                kernel_name=KERNEL, language="python", cwd=os.getcwd(), progress_bar=True,
            )
        except NoSuchKernel:
            raise NotebookError(
                f"Jupyter kernel '{KERNEL}' not found: run `make venv` or `python -m depthcast kernel`"
            ) from None
        except papermill.PapermillExecutionError as err:
            raise NotebookError(f"{src}: cell {err.exec_count} raised {err.ename}: {err.evalue}") from None
        nb = nbformat.read(executed, as_version=4)
        _strip_volatile(nb)
        nbformat.write(nb, executed)
        html, _ = HTMLExporter().from_notebook_node(nb)
        (tmp / targets[1].name).write_text(html, encoding="utf-8")
        for target in targets:
            (tmp / target.name).replace(target)
    return targets


def register_kernel() -> str:
    """Register this interpreter as the ``depthcast`` kernel inside its own prefix (the venv)."""
    import sys

    from ipykernel.kernelspec import install

    return install(kernel_name=KERNEL, display_name=f"Python ({KERNEL})", prefix=sys.prefix)
