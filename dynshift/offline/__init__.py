"""Offline RL on target plus source data: IQL with the IGDF add-on and baselines."""
