"""Indirect tire-pressure monitoring from ABS tooth timestamps."""
