"""Training of ACT policies (datasets, trainer). The policy node never imports this."""
