"""Visualisation: paper-style PNG figures made from recorded runs."""
