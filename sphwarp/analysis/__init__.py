"""Exact solutions and diagnostics for the paper's test problems."""
