"""act_eval_orchestrator."""
