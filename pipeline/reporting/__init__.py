"""Reporting: the QA canvas and figures, the HTML report, the check against the virtual speaker."""
