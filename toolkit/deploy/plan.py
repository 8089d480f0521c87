"""What a deployed follower needs of its scenario, without the plant or the simulator.

Placeholder: the plan lands with issue 22's follower work.
"""

__all__: list[str] = []
