"""Reports written from simulation results (Markdown plus matplotlib figures)."""
from __future__ import annotations

from sim_core.reports.reproduction import ReproductionResult, paper_cases, reproduce_paper

__all__ = ["ReproductionResult", "paper_cases", "reproduce_paper"]
