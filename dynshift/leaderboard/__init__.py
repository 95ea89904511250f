"""The ground-truth leaderboard: scorers judged against labelled, behaviour-matched data."""

from dynshift.leaderboard.board import BoardConfig, run_board
from dynshift.leaderboard.judge import Standing, standings
from dynshift.leaderboard.suite import SUITES, Case, SuiteConfig

__all__ = ["SUITES", "BoardConfig", "Case", "Standing", "SuiteConfig", "run_board", "standings"]
