# torchrl CSVLogger: <run dir>/logs/metrics/scalars/{train,eval,time}/*.csv
name: csv
