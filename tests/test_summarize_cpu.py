"""experiments/scripts/summarize_cpu.py's binning of the training return."""

import numpy as np

from .scripts import load_script


def _script():
    return load_script("summarize_cpu")


def test_binned_means_are_the_means_of_each_bin_and_nan_where_empty():
    x = np.array([0.0, 1.0, 2.5, 3.0, 9.9, 10.0])
    y = np.array([1.0, 3.0, 5.0, np.nan, 7.0, 9.0])
    edges = np.array([0.0, 2.0, 4.0, 6.0, 10.0])
    out = _script().binned(x, y, edges)
    # [0, 2): 1, 3; [2, 4): 5 (the NaN left out); [4, 6): none; [6, 10]: 7, 9 (the end included)
    np.testing.assert_array_equal(out, [2.0, 5.0, np.nan, 8.0])
