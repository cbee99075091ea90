"""The ingest stage: logs (CAN + DBC, or CSV tables) and a vehicle profile in, one Parquet per drive on the
20 ms grid and a report counting every frame read, decoded and rejected (by reason) out.

Modules and their public names:
    drive     what a drive is and where its sources are: find_drives, Drive, SourceClock, TableSamples,
              read_table, estimate_offset and align_source (a table source's clock offset onto the CAN clock)
    sources   a drive's sources read as chunks and samples, with per-process caches of the profile and the
              decode plan: drive_sources, can_chunks, read_tables, table_samples, estimated_clocks,
              profile_of, plan_of, time_base_of
    stage     the stage: IngestConfig, run_ingest (a map over drives on any Executor), ingest_drive,
              ingest_log, find_inputs, LogReport
"""
