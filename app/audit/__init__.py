"""The append-only record of every change: who, when, what and from where."""
