"""Reports: residual plots and per-view errors."""
