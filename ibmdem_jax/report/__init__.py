"""Reports that read run files only: the bed report, the sweep report, plots, packing views and the time-series analysis."""
