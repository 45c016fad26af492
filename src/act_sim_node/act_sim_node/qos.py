"""Moved to `act_sim_node.contract.qos`; this re-export stays until every caller moved."""
from .contract.qos import (CLOCK_QOS, COMMAND_QOS, CONTROLLER_QOS, OBSERVATION_QOS,  # noqa: F401
                           RECORDER_QOS)
