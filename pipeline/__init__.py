"""Data and orchestration: vehicle profiles, log readers, decoding, resampling,
episodes, the synthetic SUV, evaluation, reports, replay, closed-loop tracking, the CLI."""
