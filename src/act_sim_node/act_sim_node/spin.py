"""Moved to `act_sim_node.contract.spin`; this re-export stays until every caller moved."""
from .contract.spin import guard, spin_node  # noqa: F401
