"""Inference loops: enhancing logs with dense metric depth (`enhance`), and evaluation."""
