"""Placeholder of the deployment transport layer (issue 22): session."""

__all__: list[str] = []
