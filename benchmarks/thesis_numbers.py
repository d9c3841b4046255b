"""The thesis' published figures (../shared/seed/, Chapter 5), mAP and AP in %, for benchmarks/thesis_tables.py.

Tables 5.1-5.4: SUN RGB-D test set, 19 classes, fine-tuned ImageNet/VOC networks, GPU. Tables
5.5-5.8: the thesis' own indoor video (about 2000 frames, 11 classes), F-R-CNN-D fine-tuned on
SUN RGB-D only.
"""

THESIS_DATA = {
    "still": "SUN RGB-D test set, 19 classes, networks fine-tuned from ImageNet/VOC weights (F-R-CNN: VGG-16 at 600 px; SSD: 300x300), 2 GTX 1080Ti",
    "video": "the thesis' indoor video dataset (about 2000 frames, 11 classes), F-R-CNN-D fine-tuned on SUN RGB-D only",
}

# Table 5.1: class -> (R-CNN-D, F-R-CNN R[GB]-D, F-R-CNN RGB lr=0.001, lr=0.002, F-R-CNN RGB-D lr=0.001, lr=0.002)
T51_COLUMNS = ("R-CNN-D [46]", "F-R-CNN R[GB]-D", "F-R-CNN lr=0.001", "F-R-CNN lr=0.002", "F-R-CNN-D lr=0.001", "F-R-CNN-D lr=0.002")
T51_ROWS = {
    "bathtub": (49.56, 8.06, 51.99, 48.41, 52.56, 47.16),
    "bed": (75.97, 60.96, 71.73, 72.90, 72.60, 72.22),
    "bookshelf": (34.99, 28.48, 44.32, 44.21, 45.11, 45.62),
    "box": (5.78, 11.13, 14.38, 17.30, 17.59, 17.91),
    "chair": (41.22, 47.23, 55.27, 55.64, 55.74, 55.93),
    "counter": (8.08, 40.23, 49.37, 50.25, 48.52, 49.65),
    "desk": (16.55, 14.78, 26.67, 24.95, 25.43, 26.47),
    "door": (4.17, 35.63, 54.66, 52.41, 53.08, 52.13),
    "dresser": (31.38, 27.70, 37.93, 37.04, 36.82, 36.73),
    "garbage bin": (46.83, 35.57, 53.84, 52.44, 54.16, 51.95),
    "lamp": (21.98, 43.63, 53.91, 52.39, 53.48, 53.83),
    "monitor": (10.77, 18.54, 43.31, 45.28, 45.44, 44.43),
    "night stand": (37.17, 29.20, 52.91, 51.81, 53.01, 54.67),
    "pillow": (16.5, 31.19, 46.27, 46.19, 44.80, 44.61),
    "sink": (41.92, 41.65, 60.62, 58.89, 59.85, 63.47),
    "sofa": (41.2, 33.66, 46.32, 48.38, 48.31, 51.49),
    "table": (43.02, 33.86, 43.13, 44.20, 43.45, 44.30),
    "tv": (32.92, 13.60, 38.08, 36.07, 35.22, 33.45),
    "toilet": (69.84, 71.62, 79.65, 79.71, 83.52, 84.81),
    "mAP": (35.20, 32.99, 48.65, 48.34, 48.88, 48.97),
}

T52 = {"SSD-RGB": 52.81, "SSD-RGB'": 52.73, "SSD-D+": 48.05, "SSD-D": 47.15}

# Table 5.3: (level, networks) -> mAP
T53 = {
    ("decision", "SSD-RGB and SSD-D"): 52.04,
    ("detection", "SSD-D and SSD-D+"): 49.96,
    ("detection", "SSD-RGB and SSD-RGB'"): 53.86,
    ("detection", "SSD-RGB and SSD-D+"): 54.34,
    ("detection", "SSD-RGB and SSD-D"): 54.80,
}

T54 = {"R-CNN-D [46]": 35.20, "SSD-D+": 48.05, "F-R-CNN": 48.34, "F-R-CNN-D": 48.97, "SSD-RGB": 52.81, "SSD-RGB and SSD-D": 54.80}

T55 = {0.3: 37.48, 0.1: 37.1, 0.05: 36.81}  # F-R-CNN-D, NMS threshold -> mAP, no tracking

# Table 5.6: (NMS after tracking or None, NMS before) -> mAP, MF tracking
T56 = {(None, 0.3): 39.32, (None, 0.1): 39.39, (None, 0.05): 39.43, (0.3, 0.3): 38.99, (0.3, 0.1): 38.86, (0.3, 0.05): 38.77}

# Table 5.7: NMS before -> {W: mAP}, MF + moving average, no NMS after
T57 = {
    0.05: {5: 41.07, 10: 41.47, 15: 41.75, 20: 41.52, 25: 41.47, 50: 41.14, 100: 39.83},
    0.3: {5: 41.07, 10: 41.49, 15: 41.89, 20: 41.64, 25: 41.24, 50: 40.86, 100: 38.35},
}

# Table 5.8: class -> (no tracking, MF, MF + moving average W = 15), NMS 0.3 before
T58 = {
    "bed": (47.12, 48.25, 57.57), "box": (0.02, 0.11, 0.08), "chair": (36.16, 38.71, 40.34),
    "desk": (20.93, 23.58, 26.48), "door": (10.57, 13.58, 14.42), "lamp": (66.24, 67.83, 68.88),
    "monitor": (67.95, 67.59, 71.68), "night stand": (26.32, 32.48, 38.23), "pillow": (73.97, 74.45, 74.96),
    "sofa": (60.84, 63.22, 64.86), "table": (2.21, 2.67, 3.32),
}  # fmt: skip
T58_MAP = (37.48, 39.32, 41.89)
