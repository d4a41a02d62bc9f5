"""Planning layer: the self-motion manifold, its topology, route selection and the numerical competitors."""
