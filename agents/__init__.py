"""Built-in robot programs (installed as ``swarmrt.agents``): one module per kind of agent."""
