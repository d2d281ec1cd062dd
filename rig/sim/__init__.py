"""Simulated rigs: scenes whose forward images and exact transport are both known."""
