"""Batch experiments: the compiled closed loop, the paper's runs, tables and figures."""
