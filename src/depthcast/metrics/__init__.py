"""Evaluation metrics shared by the chapters."""
