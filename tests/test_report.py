"""Rendering helpers: notebook execution leaves nothing half-written; tables carry their sources;
the benchmark harness checks its two implementations agree."""

import json
import shutil

import pandas as pd
import pytest

from depthcast import bench
from depthcast.config import preset
from depthcast.report.notebooks import NotebookError, execute
from depthcast.report.tables import MEASURED, THESIS, label_to_name, latex_text, with_sources, write_table

NOTEBOOK = """# %% tags=["parameters"]
value = 0
out_root = "results"

# %%
import pathlib
table = pathlib.Path(out_root) / "demo" / "tables" / "tab_demo.csv"
table.parent.mkdir(parents=True)
table.write_text("a\\n1\\n")

# %%
import sys
print("a warning for the log", file=sys.stderr)

# %%
assert value == 1, "value must be 1\\nsecond line"
print("ran with", value)
"""


@pytest.mark.timeout(180)
def test_notebook_publishes_all_or_nothing(tmp_path):
    (tmp_path / "nb").mkdir()
    (tmp_path / "nb" / "demo.py").write_text(NOTEBOOK)
    res = tmp_path / "res"
    out = execute("demo", {"value": 1}, notebooks=tmp_path / "nb", results=res)
    assert [p.name for p in out] == ["demo.html", "demo.ipynb", "tables"]
    assert "ran with 1" in (res / "demo/demo.ipynb").read_text()
    # the report: outputs without code, the run's parameters once (papermill's value, not the default)
    html = (res / "demo/demo.html").read_text()
    assert "ran with 1" in html and "import pathlib" not in html and "print(" not in html
    assert html.count("Parameters of this run") == 1 and "<code>value = 1</code>" in html and "value = 0" not in html
    assert "out_root" not in html and "a warning for the log" not in html
    ipynb = (res / "demo/demo.ipynb").read_text()
    assert "import pathlib" in ipynb and "a warning for the log" in ipynb   # the notebook keeps code and log
    assert (res / "demo/tables/tab_demo.csv").read_text() == "a\n1\n"
    assert sorted(p.name for p in res.iterdir()) == ["demo"]  # no staging left behind
    shutil.rmtree(res)
    with pytest.raises(NotebookError, match="cell 5 raised AssertionError: value must be 1$"):
        execute("demo", {"value": 2}, notebooks=tmp_path / "nb", results=res)
    assert list(res.iterdir()) == []  # the table written before the failing cell was not published


def test_tables_are_named_after_the_label_and_say_where_rows_come_from(tmp_path):
    measured = pd.DataFrame({"method": ["ours"], "abs_rel": [0.1234567]})
    reported = pd.DataFrame({"method": ["ours"], "abs_rel": [0.115]})
    df = with_sources(measured, reported)
    assert list(df["source"]) == [MEASURED, THESIS]
    paths = write_table(df, "ch4", "tab:staticVSdynamic", root=tmp_path)
    assert label_to_name("tab:staticVSdynamic") == "tab_staticVSdynamic"
    assert paths["csv"] == tmp_path / "ch4/tables/tab_staticVSdynamic.csv"
    assert pd.read_csv(paths["csv"])["abs_rel"].tolist() == [0.1234567, 0.115]
    assert "0.1235" in paths["md"].read_text() and "\\label{tab:staticVSdynamic}" in paths["tex"].read_text()


@pytest.mark.timeout(180)
def test_depth_metric_benchmark_writes_its_json(tmp_path):
    cfg = preset("smoke").bench.model_copy(update={"repeats": 1, "n_images": 1})
    out = bench.run("depth_metrics", cfg, out_dir=tmp_path)
    res = json.loads(out.read_text())
    assert res["machine"]["torch_threads"] >= 1
    assert res["results"]["speedup_ratio"] > 0  # the values were checked equal inside the benchmark
    with pytest.raises(FileNotFoundError, match=r"known: .*depth_metrics"):
        bench.run("nope", cfg, out_dir=tmp_path)


def test_latex_escapes_text_but_not_formulas():
    assert latex_text("50% of a_b, 1.25^k") == r"50\% of a\_b, 1.25\textasciicircum{}k"
    assert latex_text(r"$\frac{|d|}{d_i}$ & more") == r"$\frac{|d|}{d_i}$ \& more"
    assert latex_text("costs $5") == r"costs \$5"
    assert latex_text("A → B ± 1") == r"A $\rightarrow$ B $\pm$ 1"
    assert latex_text("$5 → 6") == r"\$5 $\rightarrow$ 6"


def test_markdown_cells_keep_their_pipes(tmp_path):
    df = pd.DataFrame({"formula": [r"$\frac{|d - \hat d|}{d}$"], "value": [1.0]})
    row = write_table(df, "x", "tab:pipes", root=tmp_path)["md"].read_text().splitlines()[-1]
    assert r"\|d - \hat d\|" in row
    assert row.count("|") - row.count(r"\|") == 3  # two columns: three cell borders


def test_train_once_trains_a_missing_run_only_and_keeps_its_minutes(tmp_path):
    calls = []

    def train(run_dir=tmp_path / "run"):
        calls.append(1)
        run_dir.mkdir(exist_ok=True)
        (run_dir / "model.safetensors").write_bytes(b"w")

    first = bench.train_once(tmp_path / "run", train, "model.safetensors")
    again = bench.train_once(tmp_path / "run", train, "model.safetensors")
    assert calls == [1] and first == again and first is not None and first >= 0   # reused, minutes kept
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "model.safetensors").write_bytes(b"w")
    assert bench.train_once(other, train, "model.safetensors") is None and calls == [1]   # trained elsewhere: no time known


def test_selected_arms_runs_the_named_arms_and_keeps_the_recorded_rows_with_their_host(tmp_path, monkeypatch):
    arms = {"baseline": 0, "wide": 1, "new": 2}
    recorded = tmp_path / "levers.json"
    recorded.write_text(json.dumps({"machine": {"platform": "old-host"}, "results": {"arms": {
        "baseline": {"abs_rel": 0.25}, "wide": {"abs_rel": 0.29, "machine": {"platform": "other-host"}},
        "dropped": {"abs_rel": 0.5}}}}))
    monkeypatch.delenv("BENCH_ONLY", raising=False)
    assert bench.selected_arms("BENCH_ONLY", arms, recorded) == (["baseline", "wide", "new"], {})   # unset: all, nothing kept
    monkeypatch.setenv("BENCH_ONLY", "new")
    to_run, kept = bench.selected_arms("BENCH_ONLY", arms, recorded)
    assert to_run == ["new"]
    # a kept row gets the file's host unless it has its own; an arm no longer in ARMS has no row
    assert kept == {"baseline": {"machine": {"platform": "old-host"}, "abs_rel": 0.25},
                    "wide": {"machine": {"platform": "other-host"}, "abs_rel": 0.29}}
    monkeypatch.setenv("BENCH_ONLY", "new,nosuch")
    with pytest.raises(SystemExit, match="BENCH_ONLY: no arm nosuch"):
        bench.selected_arms("BENCH_ONLY", arms, recorded)
