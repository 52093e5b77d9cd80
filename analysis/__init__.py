"""tapsuite.analysis: statistics of tapped-packing volume data.

Imports nothing else of tapsuite; works on volume data from either engine or
from an experiment. Submodules:

- :mod:`analysis.store`       the HDF5 results store (schema owner, writer, reader)
- :mod:`analysis.ks`          two-sample Kolmogorov-Smirnov distance and critical values
- :mod:`analysis.convergence` convergence of a sequence of ensemble histograms, I(A)
- :mod:`analysis.ergodicity`  autocorrelation, uncorrelated subsample, D^A(n), ergodicity gap
- :mod:`analysis.edwards`     overlapping-histogram test of Edwards' canonical assumption
- :mod:`analysis.io`          load volume data from the store, CSV or NPZ
- :mod:`analysis.figures`     the paper's Figs. 1-5 (matplotlib, Agg)
- :mod:`analysis.report`      report.html / report.md / summary.json
"""

from analysis.store import ResultsStore, Results, StoreError, open_results

__all__ = ["ResultsStore", "Results", "StoreError", "open_results"]
