"""Human-aware text reasoning: task text + human-state stream -> structured robot instructions."""
