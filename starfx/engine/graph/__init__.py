"""What a pipeline is: the stage registry and param specs, the YAML graph, a pair's overrides."""
