"""Recipes: workflows as named, cached, resumable steps (`dynshift pipeline`)."""

from dynshift.recipes.recipe import Recipe, Step, load_recipe
from dynshift.recipes.runner import run_recipe, states

__all__ = ["Recipe", "Step", "load_recipe", "run_recipe", "states"]
