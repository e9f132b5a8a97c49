"""Background jobs: `robograsp` CLI commands run as subprocesses from the app (issue 8)."""
