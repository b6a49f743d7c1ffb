"""Renderers that write folders `ese analyze` reads: the C toy integrator and a Mitsuba 3 adapter."""
