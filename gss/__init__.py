"""gss package."""
