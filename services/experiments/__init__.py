"""Reproductions of the paper's figures and the evaluation report."""
