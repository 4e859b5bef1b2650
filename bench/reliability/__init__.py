"""`make reliability` (``python -m bench.reliability``) and the scenarios the CI tests share."""
