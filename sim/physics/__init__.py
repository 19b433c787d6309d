"""Physics of the twin: Earth rate, RLG error model, noise processes, bias table and platform."""
