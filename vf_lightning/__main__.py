from vf_lightning.cli import main

main()
