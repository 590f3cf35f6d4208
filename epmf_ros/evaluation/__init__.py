"""evaluation: bags, dataset folders and nuScenes dataroots replayed through core, scored per distance bin
and written as a report; the `epmf eval` command.

Imports base, core, datasets and ros (bags are read through ros/). Never torch.
"""
