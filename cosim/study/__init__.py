"""Studies: study files (variants of one scenario) and their run on a Dask cluster."""
