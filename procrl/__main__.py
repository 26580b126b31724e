"""``python -m procrl`` runs training, as ``python -m procrl.train`` does."""

from procrl.train import cli

cli()
