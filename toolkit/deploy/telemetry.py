"""Telemetry of a deployed follower: one message per control tick, and each sender's drops.

Placeholder: the layout lands with issue 22's recorder work.
"""

__all__: list[str] = []
