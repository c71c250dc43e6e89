"""Validation checks that drive the library (they import it; it never imports them)."""
