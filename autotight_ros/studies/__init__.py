"""Studies as independent Dask tasks (``autotight-study``): tightness maps and learning scaling."""
