"""From logs to training data: time sync, zone layout, triplets, the dataset on disk.

`ingest.ingest_logs` writes a dataset folder (format in `store`); `dataset.TripletDataset` reads it
for training (that module imports torch; the others need only numpy and OpenCV).
"""
