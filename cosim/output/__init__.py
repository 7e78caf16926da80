"""What a run leaves: the results directory (metrics.json, timeseries.csv, report.png), study plots, animation, progress bar."""
