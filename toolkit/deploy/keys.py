"""Placeholder of the deployment transport layer (issue 22): keys."""

__all__: list[str] = []
