"""act_sim_node."""
