"""masslift.core: what every package may import. Torch-free, MuJoCo-free and small: the object
split, the statistics, the machine description and the mass-estimate value with view fusion."""
