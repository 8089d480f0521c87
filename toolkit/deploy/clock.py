"""Placeholder of the deployment transport layer (issue 22): clock."""

__all__: list[str] = []
