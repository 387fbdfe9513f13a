"""Figures and the self-contained HTML report of a posterior (matplotlib imported lazily)."""

from .html import CITATION, method_paragraph, render_report, write_report

__all__ = ["CITATION", "method_paragraph", "render_report", "write_report"]
