"""A lobe times a constant (what ``fitkit.normalized`` returns)."""

from ._base import AbstractLobe, as_float


class Scaled(AbstractLobe):
    """f = scale × lobe(wi, wo)."""

    lobe: AbstractLobe
    scale: object

    def __init__(self, lobe: AbstractLobe, scale):
        if not isinstance(lobe, AbstractLobe):
            raise TypeError(f"Scaled(lobe=...) must be a fitkit lobe, got {type(lobe).__name__}")
        self.lobe = lobe
        self.scale = as_float(scale)

    def _eval(self, wi, wo):
        return self.scale * self.lobe._eval(wi, wo)

    def normal_albedo(self):
        return self.scale * self.lobe.normal_albedo()

    def quadrature_hint(self):
        return self.lobe.quadrature_hint()

    def sample(self, wi, u):
        return self.lobe.sample(wi, u)

    def pdf(self, wi, wo):
        return self.lobe.pdf(wi, wo)

    def sampling_weight(self, wi):
        return self.scale * self.lobe.sampling_weight(wi)
