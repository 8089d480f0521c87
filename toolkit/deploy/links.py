"""Placeholder of the deployment transport layer (issue 22): links."""

__all__: list[str] = []
