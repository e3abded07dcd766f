"""On-line terrain identification: window rules, the Bayes filter, posterior trust."""
