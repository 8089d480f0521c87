"""Controller side: graph, leader, observer, envelopes, RBF network and laws.

Nothing in this package imports the plant or Pinocchio: a controller sees only
measurements, its own observer, and the packets of its neighbours.
"""

# The public face is the modules themselves, each with its own ``__all__``; nothing is
# imported here, so that ``import toolkit.control.graph`` loads no law and no numba.
__all__ = ["constraint", "graph", "laws", "leader", "observer", "rbf", "switching"]
