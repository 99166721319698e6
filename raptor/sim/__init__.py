"""The simulated robot: the physical plant shared by the simulated devices, `raptor sim`, demo."""
