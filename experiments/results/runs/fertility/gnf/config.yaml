method: gnf
