"""A deployed follower: the law, its observer and the zero-order hold in a process of its own.

Placeholder: the agent lands with issue 22's follower work. It must never import
the plant or the simulator (a forbidden import contract holds this).
"""

__all__: list[str] = []
