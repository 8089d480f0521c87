"""Placeholder of the deployment transport layer (issue 22): wire."""

__all__: list[str] = []
