"""Running pairs: the plan of each, the one walker of its nodes, execution, the shoot."""
