"""Control: the law (potential well -> feature velocity -> motor rates) and the model-less Jacobian."""
