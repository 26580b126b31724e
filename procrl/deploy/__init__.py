"""Running a trained controller on a plant: ONNX export (:mod:`.export`, the one
module here that needs torch), the supervisor with its fault handling
(:mod:`.supervisor`), the OPC UA loop (:mod:`.serve`, :mod:`.opcua`,
:mod:`.certificate`) and a simulated plant served over OPC UA for testing it
(:mod:`.plant_server`, which steps :mod:`procrl.plant`). The loop itself needs only
numpy, onnxruntime and asyncua (:mod:`procrl_runtime`).
"""
