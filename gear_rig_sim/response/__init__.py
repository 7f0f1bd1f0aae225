"""
Response analysis of a sweep point.

Order spectra, Poincare sections, classification, Lyapunov exponents, their side file and figures.
Pure numpy/scipy/matplotlib over the model; no ROS.
"""
