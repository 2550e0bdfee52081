"""The networks (RoadSal, Net1, SalFCN, drivers), their losses and fusions, and inference."""
