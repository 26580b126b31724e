"""``python -m procrl`` runs training, as ``python -m procrl.train`` does."""

from procrl.rl.train import cli

cli()
