"""Writers and readers of run results (HDF5), and the plots drawn from them."""
