"""Training the twin: the paper's losses, the data (procedural and photo-textured scenes, the
benchmark layouts), augmentation, and `phasor-train`. Nothing here is needed to run the model."""
