"""Material parameters identified from test data (``fenicsx-drape fit``, docs/fit.md).

- :mod:`fenicsx_drape.fit.csvdata`: the test-data CSV files (named columns, clear errors);
- :mod:`fenicsx_drape.fit.c12basis`: C12(|γ|) as a polynomial or a table, linear in its
  parameters;
- :mod:`fenicsx_drape.fit.shear`: C12 from bias-extension (three-zone energy method) and
  picture-frame data by linear least squares;
- :mod:`fenicsx_drape.fit.elastica`: the heavy elastica (cantilever under its own weight);
- :mod:`fenicsx_drape.fit.bending`: D11, D22 from Peirce overhangs or measured profiles;
- :mod:`fenicsx_drape.fit.figures`: data against fit, PNG;
- :mod:`fenicsx_drape.fit.command`: the ``fit`` verb of the command line.
"""
