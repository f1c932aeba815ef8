"""Networks, one module per family; depth models are loaded by name through :mod:`.registry`."""
