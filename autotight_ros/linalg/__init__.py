"""Linear algebra below every other layer: one symmetric vectorisation (``svec``), one pruner of
dependent constraint matrices (``prune``), sparse symmetric matrices (``sym_sparse``), LAPACK
wrappers for tiny matrices (``lapack``), central finite differences (``finite_diff``)."""
