"""ModalCat co-simulation master: FMU loading, coupling, contact law, scenarios, recording,
EN 50318 metrics, report and command-line interface."""
