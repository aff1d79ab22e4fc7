"""FacePolicy training side: corpus, 3DFacePolicy model, evaluation and ONNX export."""
