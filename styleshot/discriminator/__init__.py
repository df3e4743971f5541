"""Style discriminators: map a behaviour window's features to a latent style vector on the simplex."""

from styleshot.discriminator.granular_ball import Ball, GranularBallDiscriminator

__all__ = ["Ball", "GranularBallDiscriminator"]
