# The pipeline. Each stage declares exactly the params it reads and depends on the modules that
# compute its outputs (not on all of src/), so touching one chapter does not rerun another.
# Shared plumbing is deliberately not a dep: cli.py only dispatches, config.py's schema changes
# show up in params.yaml, io.py/errors.py do not change what is written.
# Small results (metrics, tables, figures, executed notebooks) are committed to git
# (cache: false); big artefacts (data, checkpoints) go to the DVC cache.
stages:
  background:
    cmd: python -m depthcast background
    deps:
      - src/depthcast/experiments/background.py
      - src/depthcast/metrics/depth.py
    params:
      - eval
      - background
    metrics:
      - results/background/metrics/depth_metrics.json:
          cache: false

  notebook_background:
    cmd: python -m depthcast notebook background
    deps:
      - notebooks/background.py
      - results/background/metrics/depth_metrics.json
      - data/reference/background
      - src/depthcast/experiments/background.py
      - src/depthcast/metrics/depth.py
      - src/depthcast/report
    params:
      - eval
      - background
    outs:
      - results/background/background.ipynb:
          cache: false
      - results/background/background.html:
          cache: false
      - results/background/tables:
          cache: false
      - results/background/figures:
          cache: false

  # Reads the chapters' per-image results; each chapter adds its result files here as deps.
  claims:
    cmd: python -m depthcast claims
    deps:
      - src/depthcast/claims
      - src/depthcast/metrics/depth.py
    outs:
      - results/claims.json:
          cache: false

  notebook_claims:
    cmd: python -m depthcast notebook claims
    deps:
      - notebooks/claims.py
      - results/claims.json
      - src/depthcast/report
    outs:
      - results/claims/claims.ipynb:
          cache: false
      - results/claims/claims.html:
          cache: false
      - results/claims/tables:
          cache: false
      - results/claims/figures:
          cache: false
