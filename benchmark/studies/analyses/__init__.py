"""Study-specific steps, each registered as a hook of its study in the catalogue: the
consistency study's t-SNE analysis (``consistency``) and the transfer study's run and table
(``transfer``)."""
