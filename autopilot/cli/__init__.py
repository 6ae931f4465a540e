"""``autopilot``: one module per command; ``autopilot.cli.main`` builds the parser."""
