"""The model contract, read and written exactly as the browser reads it: the manifest, the window
arithmetic, actions and DDIM, the reference streaming loop over the ONNX graphs, and export."""
