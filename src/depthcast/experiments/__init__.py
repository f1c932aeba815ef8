"""What each chapter trains and evaluates; one module per chapter (plus background)."""
