# The paper's experiments in a container; tables land in ./results on the host.
# (The REST service with its SQLite volume joins this file with the service work.)
services:
  sweep:
    build: .
    command: ["sweep", "--family", "paper", "--event", "oct2005", "--workers", "2", "--out", "/results"]
    volumes:
      - ./results:/results
