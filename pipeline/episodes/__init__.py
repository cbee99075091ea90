"""The episodes stage: ingested logs in, clean normalised train/val/test episodes and seeded evaluation windows
with their vehicle-frame origins out.

Modules and their public names:
    splits    how logs and time blocks are assigned to splits (never by window): SPLITS, SplitConfig,
              split_logs, assign_logs, time_labels, GUARD
    envelope  the training envelope (evaluate's envelope.json): quantity_names, quantities, ranges, Box,
              windows_outside, MAX_OUTSIDE_SHARE
    stage     the stage: EpisodesConfig, run_episodes, and its steps (split_runs, trim_standstill,
              fit_train_normalisation, draw_windows, train_pose_windows)
"""
