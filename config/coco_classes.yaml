# COCO class name (as in ../shared/models/yolox-nano/coco_classes.txt, output order) ->
# project class (one of semantics.classes in default.yaml), or null = not an object the map keeps.
# Used by `--detector onnx:MODEL` and by `file:` detections that carry COCO names.
coco_to_project:
  person: null
  bicycle: null
  car: null
  motorbike: null
  aeroplane: null
  bus: null
  train: null
  truck: null
  boat: null
  "traffic light": null
  "fire hydrant": null
  "stop sign": null
  "parking meter": null
  bench: null
  bird: null
  cat: null
  dog: null
  horse: null
  sheep: null
  cow: null
  elephant: null
  bear: null
  zebra: null
  giraffe: null
  backpack: null
  umbrella: null
  handbag: null
  tie: null
  suitcase: null
  frisbee: null
  skis: null
  snowboard: null
  "sports ball": null
  kite: null
  "baseball bat": null
  "baseball glove": null
  skateboard: null
  surfboard: null
  "tennis racket": null
  bottle: bottle
  "wine glass": cup
  cup: cup
  fork: null
  knife: null
  spoon: null
  bowl: null
  banana: null
  apple: null
  sandwich: null
  orange: null
  broccoli: null
  carrot: null
  "hot dog": null
  pizza: null
  donut: null
  cake: null
  chair: chair
  sofa: sofa
  pottedplant: plant
  bed: bed
  diningtable: table
  toilet: toilet
  tvmonitor: monitor
  laptop: laptop
  mouse: null
  remote: null
  keyboard: keyboard
  "cell phone": null
  microwave: microwave
  oven: oven
  toaster: null
  sink: sink
  refrigerator: refrigerator
  book: book
  clock: clock
  vase: vase
  scissors: null
  "teddy bear": null
  "hair drier": null
  toothbrush: null
