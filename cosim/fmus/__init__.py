"""The FMUs ModalCat ships: building them (pythonfmu, cached by source hash) and their variable tables."""
