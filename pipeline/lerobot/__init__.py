"""LeRobot datasets (v3) in and out of demo stores: `export_lerobot`, `ingest_lerobot`."""
