"""Loss functions; each thesis equation lives in exactly one function here (named in its docstring)."""
