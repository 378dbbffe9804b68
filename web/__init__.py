"""The live web view of a swarm run, and the same page for a finished run's report."""
