# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The claims ledger
#
# Each claim of the thesis (DESIGN §7), tested on the result files the pipeline measured
# (`results/claims.json`, written by the `claims` stage from `depthcast.claims.ledger`).
# The effect is signed so that **> 0 is the thesis's direction**; the interval is a 95 %
# bootstrap interval (paired over test images, or over seeds). Verdict: interval above 0 →
# *reproduced*, below 0 → *not reproduced*, straddling 0 → *inconclusive*; a claim whose results
# do not exist yet reads *not measured yet*.

# %% tags=["parameters"]
params_path = "params.yaml"
out_root = "results"  # where tables and figures go (the runner stages them, then publishes)
claims_path = "results/claims.json"

# %%
import json
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from IPython.display import Markdown, display

from depthcast.report.figures import apply_style, save_figure
from depthcast.report.tables import write_table

apply_style()
ledger = json.load(open(claims_path))
rows = []
for cid, c in ledger.items():
    iv = c["interval"]
    rows.append({
        "claim": cid, "chapter": c["chapter"], "verdict": c["verdict"],
        "effect": "" if c["effect"] is None else f"{c['effect']:+.4g}",
        "95% interval": "" if iv is None else f"[{iv[0]:+.4g}, {iv[1]:+.4g}]",
        "statement": c["statement"], "evidence": c["detail"],
    })
df = pd.DataFrame(rows)
paths = write_table(df, "claims", "claims_ledger", caption="Claims of the thesis tested on the measured results",
                    root=Path(out_root))

# %%
display(df["verdict"].value_counts().rename("claims").to_frame())

# %%
display(Markdown(paths["md"].read_text()))

# %% [markdown]
# ## Effects with their intervals
# One row per claim; claims without results yet are marked where their interval will appear.

# %%
colours = {"reproduced": "tab:green", "not reproduced": "tab:red", "inconclusive": "tab:orange"}
fig, ax = plt.subplots(figsize=(6.5, 0.28 * len(ledger) + 1))
ids = list(ledger)
for i, cid in enumerate(ids):
    c = ledger[cid]
    if c["interval"] is None:
        ax.annotate(c["verdict"], (0, i), xytext=(6, 0), textcoords="offset points", va="center",
                    color="tab:gray", fontsize=7)
        ax.plot(0, i, "x", color="tab:gray")
        continue
    lo, hi = c["interval"]
    ax.plot([lo, hi], [i, i], color="k", lw=1)
    ax.plot(c["effect"], i, "o", color=colours.get(c["verdict"], "tab:gray"))
ax.axvline(0, color="tab:gray", lw=0.8)
ax.set_yticks(range(len(ids)), ids)
ax.invert_yaxis()
ax.set_xlabel("effect (> 0: the thesis's direction), 95 % bootstrap interval")
save_figure(fig, "claims", "fig:claims_effects", root=Path(out_root))
plt.show()
