"""Running a scenario: the streamed log (log), the logged advance (loop), the shared run (scenario_run)."""
