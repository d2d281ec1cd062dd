"""Capture methods: planners that turn observed frames into transport."""

from .plan import CaptureResult, Method, Plan, capture, get_method, method_names

__all__ = ["CaptureResult", "Method", "Plan", "capture", "get_method", "method_names"]
