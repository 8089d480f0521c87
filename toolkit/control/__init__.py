"""Controller side: graph, leader, observer, envelopes, RBF network and laws.

Nothing in this package imports the plant or Pinocchio: a controller sees only
measurements, its own observer, and the packets of its neighbours.
"""
