"""Style discriminators: map a behaviour window's features to a latent style vector on the simplex."""

from styleshot.discriminator.baselines import (
    DISCRIMINATORS,
    KMeansRFDiscriminator,
    RandomForestDiscriminator,
    make_discriminator,
)
from styleshot.discriminator.granular_ball import Ball, GranularBallDiscriminator

__all__ = [
    "Ball",
    "DISCRIMINATORS",
    "GranularBallDiscriminator",
    "KMeansRFDiscriminator",
    "RandomForestDiscriminator",
    "make_discriminator",
]
