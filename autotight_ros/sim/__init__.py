"""Instance generators: random problems and planted local minima (above problems and local)."""
