"""Robot models: the Hydroid (Table I / Table IV) and the `Biped` wrapper."""
