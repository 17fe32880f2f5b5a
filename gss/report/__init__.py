"""The verification report (`gss report RUN_DIR`): tables, figures and rerun views of a run
written by `gss verify`, laid out like the paper's Sections 5–6."""

from gss.report.build import Report, build_report

__all__ = ["Report", "build_report"]
