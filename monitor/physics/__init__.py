"""The physics: belt model, simulator, Fourier fit, inversion, joint fit, laws, the paper's tables."""
