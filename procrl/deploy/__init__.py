"""A trained controller onto a plant: ONNX export (:mod:`.export`, the one module here
that needs torch), procrl's plant configs served over OPC UA through the runtime's
server (:mod:`.plant_server`), and ``serve``'s loop run in process on a transfer
function (:mod:`.simulation`). The loop itself, its supervisor and its log are the
runtime's (:mod:`procrl_runtime`, numpy, onnxruntime and asyncua, no torch).
"""
