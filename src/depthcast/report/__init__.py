"""Rendering of thesis artefacts: tables (CSV / Markdown / LaTeX) and figures (PNG)."""
