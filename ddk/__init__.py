"""Model and control mathematics on arrays (numpy/torch). Never imports `pipeline`."""
