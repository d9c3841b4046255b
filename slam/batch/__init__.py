"""`slam batch`: many recordings, each one Ray task running the pipeline in-process.

manifest.py (INPUTs and manifests -> BatchItems), task.py (one run, its row), rows.py (a run
folder's summary row), summary.py (summary.csv / summary.html), scheduler.py (Ray: scheduling,
retries, Ctrl-C, --resume). Ray is imported by scheduler.py only, when a batch runs."""
