"""The swarm's shells: asyncio, processes and the command line around the sans-IO robot of
`gcbha.agents` (ARCHITECTURE.md)."""
