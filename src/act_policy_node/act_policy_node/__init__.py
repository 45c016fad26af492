"""act_policy_node."""
