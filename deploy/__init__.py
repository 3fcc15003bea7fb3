"""Command line, graph runtime, transport, messages, MCAP record and replay."""
