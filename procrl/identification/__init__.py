"""From a plant's record to a model with its uncertainty: :mod:`record` reads and checks
the data, :mod:`fit` identifies a lag with dead time by output error, :mod:`plant_file`
writes the plant config that ``procrl.train`` takes."""
