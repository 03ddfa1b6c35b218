"""The scene side: scenes (lights, environments), the sphere renderer and the tabulation of samples, image
metrics, model selection by scene error, and the HTML fit report. NumPy and the renderer's JAX programs live
here; nothing on the fitting path imports this package."""
