"""The shared vocabulary of the flight stack: messages, topics, frames, parameters, clock, bus, commands.
Imports nothing else of ours (tests/test_architecture.py holds every package to its rules)."""
